"""`trenchbot eval table2` is a shortcut for the harness's table2 suite: same runs, resumable."""

from __future__ import annotations

import csv

import pytest

pytest.importorskip("trenchbot.sim.devices", reason="the simulator is not available")


def test_table2_shortcut_runs_the_suite_and_resumes(tmp_path, capsys):
    from trenchbot.plugins.controllers.table2 import run_table2_suite

    kwargs = dict(pairs=1, repeats=1, channels=[10], workers=1, overrides=["mission.duration_s=1"])
    rows, text = run_table2_suite(tmp_path, **kwargs)
    assert sorted(r["fusion"] for r in rows) == ["proposed", "traditional"]
    assert all(r["status"] == "completed" and r["collisions"] == 0 for r in rows)
    with (tmp_path / "results.csv").open() as handle:
        written = list(csv.DictReader(handle))
    assert {r["fusion"] for r in written} == {"traditional", "proposed"}
    assert "| 10 | proposed | 1 |" in text
    assert (tmp_path / "sweep" / "sweep.json").is_file()
    capsys.readouterr()
    again, _ = run_table2_suite(tmp_path, **kwargs)
    assert "2 already done, 0 to run" in capsys.readouterr().err
    assert again == rows
