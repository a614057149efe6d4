"""Reports: statistics checked against numpy/scipy, failures counted, paper comparison, determinism."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy import stats as sps
from trenchbot.evaluation.engines import InlineEngine, LocalEngine
from trenchbot.evaluation.report import Stats, build_report, write_report
from trenchbot.evaluation.runner import Sweep
from trenchbot.evaluation.spec import load_spec


def test_stats_match_numpy_and_scipy():
    values = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0]
    s = Stats.of(values)
    arr = np.array(values)
    assert s.n == 6 and s.mean == pytest.approx(arr.mean()) and s.median == pytest.approx(np.median(arr))
    assert s.std == pytest.approx(arr.std(ddof=1))
    lo, hi = sps.t.interval(0.95, len(arr) - 1, loc=arr.mean(), scale=sps.sem(arr))
    assert (s.ci_low, s.ci_high) == (pytest.approx(lo), pytest.approx(hi))
    one = Stats.of([2.0])
    assert one.mean == 2.0 and math.isnan(one.std) and math.isnan(one.ci_low)
    assert Stats.of([]).n == 0


def _sweep(path, out):
    spec, p = load_spec(path)
    return Sweep(spec, p, out)


def test_report_counts_failures_and_compares_with_the_paper(write_spec, tmp_path):
    path = write_spec(params={"fail_seeds": [1]},
                      paper=[{"where": {"method": "baseline", "difficulty": 1.0}, "values": {"time_s": 10.0}}])
    out = tmp_path / "out"
    _sweep(path, out).run(InlineEngine())
    report, folder = write_report(out)
    assert (report.planned, report.finished, report.failed) == (12, 8, 4)
    rows = list(csv.DictReader((folder / "summary.csv").open()))
    assert len(rows) == 4 * 3  # 4 groups x 3 metrics
    base = next(r for r in rows if r["method"] == "baseline" and r["difficulty"] == "1.0" and r["metric"] == "time_s")
    assert (base["runs_planned"], base["runs_finished"], base["runs_failed"], base["seeds"]) == ("3", "2", "1", "3")
    assert base["paper"] == "10.0"
    # the numbers are those of the result files
    values = []
    for entry in _sweep(path, out).store.read_manifest()["runs"]:
        if entry["point"] == {"method": "baseline", "difficulty": "1.0"}:
            result = _sweep(path, out).store.read_result(entry["run_id"])
            if result:
                values.append(result["metrics"]["time_s"])
    assert float(base["mean"]) == pytest.approx(np.mean(values)) and int(base["n"]) == len(values) == 2
    md = (folder / "summary.md").read_text()
    assert "failed: **4**" in md and "## Failed runs (4)" in md and "SyntheticFailure" in md
    assert "| paper | ours / paper - 1 |" in md
    rel = (np.mean(values) / 10.0 - 1) * 100
    assert f"{rel:+.1f} %" in md
    for metric in ("time_s", "length_m", "success"):
        png = folder / "plots" / f"{metric}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_is_a_pure_function_of_the_results(write_spec, tmp_path):
    path = write_spec()
    _sweep(path, tmp_path / "a").run(InlineEngine())
    # same runs, produced in two sessions on two engines
    _sweep(path, tmp_path / "b").run(InlineEngine(), limit=5)
    _sweep(path, tmp_path / "b").run(LocalEngine(2))
    a = build_report(tmp_path / "a")
    assert a.sessions == 1 and build_report(tmp_path / "b").sessions == 2
    write_report(tmp_path / "a", plots=False)
    write_report(tmp_path / "b", plots=False)
    for name in ("summary.csv", "summary.md"):
        assert (tmp_path / "a/report" / name).read_bytes() == (tmp_path / "b/report" / name).read_bytes()


def test_missing_runs_are_shown(write_spec, tmp_path):
    out = tmp_path / "out"
    _sweep(write_spec(), out).run(InlineEngine(), limit=3)
    report = build_report(out)
    assert (report.planned, report.finished, report.failed) == (12, 3, 0)
    md = (write_report(out, plots=False)[1] / "summary.md").read_text()
    assert "missing: **9**" in md
