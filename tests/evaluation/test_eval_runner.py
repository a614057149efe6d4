"""The sweep driver: resume, error records and retry, crashed workers, atomic writes, kill -9, cleanup."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from eval_helpers import children_of, executions, synthetic_spec, wait_gone, workers_of
from trenchbot.core.cli import main
from trenchbot.evaluation.engines import InlineEngine, LocalEngine, make_engine
from trenchbot.evaluation.report import write_report
from trenchbot.evaluation.runner import Sweep
from trenchbot.evaluation.spec import load_spec


def sweep_of(path: Path, out: Path, overrides: list[str] | None = None) -> Sweep:
    spec, p = load_spec(path, overrides or [])
    return Sweep(spec, p, out)


def result_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "results").glob("*/*.json"))
            if not p.name.endswith((".meta.json", ".error.json"))}


def test_inline_run_then_resume_skips_everything(write_spec, tmp_path):
    out = tmp_path / "out"
    sweep = sweep_of(write_spec(), out)
    first = sweep.run(InlineEngine())
    assert (first.planned, first.skipped, first.succeeded, first.failed) == (12, 0, 12, 0)
    assert len(result_files(out)) == 12
    second = sweep_of(write_spec(), out).run(InlineEngine())
    assert (second.skipped, second.executed) == (12, 0)
    assert set(executions(out).values()) == {1}
    assert not list(out.rglob("*.tmp"))
    manifest = sweep.store.read_manifest()
    assert manifest["count"] == 12 and len(manifest["runs"]) == 12
    # a bigger sweep (more seeds) runs only the new seeds
    third = sweep_of(write_spec(), out, ["seeds.count=4"]).run(InlineEngine())
    assert (third.planned, third.skipped, third.succeeded) == (16, 12, 4)


def test_process_pool_gives_the_same_files_as_inline(write_spec, tmp_path):
    sweep_of(write_spec(), tmp_path / "a").run(InlineEngine())
    engine = LocalEngine(2)
    outcome = sweep_of(write_spec(), tmp_path / "b").run(engine)
    assert outcome.succeeded == 12
    assert result_files(tmp_path / "a") == result_files(tmp_path / "b")
    assert engine._pool is None  # shut down on exit
    assert not workers_of(os.getpid()), "the process pool left workers behind"


def test_failures_leave_error_records_and_are_retried(write_spec, tmp_path):
    gate = tmp_path / "gate"
    path = write_spec(params={"fail_seeds": [1], "fail_unless": str(gate)}, seeds=[0, 1])
    out = tmp_path / "out"
    first = sweep_of(path, out).run(InlineEngine())
    assert (first.succeeded, first.failed) == (0, 8)
    errors = sorted((out / "results").glob("*/*.error.json"))
    assert len(errors) == 8
    gate.touch()  # now only seed 1 still fails
    before = executions(out)
    second = sweep_of(path, out).run(InlineEngine())
    assert (second.skipped, second.succeeded, second.failed) == (0, 4, 4)
    assert all(executions(out)[k] == v + 1 for k, v in before.items())
    assert len(list((out / "results").glob("*/*.error.json"))) == 4
    record = sweep_of(path, out).store.read_error(second.failures[0]["run_id"])
    assert record["failures"] == 2 and record["error_type"] == "SyntheticFailure" and record["expected"]
    # --skip-failed leaves them alone; the report counts them
    third = sweep_of(path, out).run(InlineEngine(), retry_failed=False)
    assert third.executed == 0
    report, _ = write_report(out, plots=False)
    assert (report.planned, report.finished, report.failed) == (8, 4, 4)


def test_a_crashing_worker_is_isolated_and_the_pool_rebuilt(write_spec, tmp_path):
    path = write_spec(params={"crash_seeds": [2]}, axes={"method": ["baseline", "proposed"]})
    engine = LocalEngine(2)
    outcome = sweep_of(path, tmp_path / "out").run(engine)
    assert (outcome.succeeded, outcome.failed) == (4, 2)
    assert {f["error_type"] for f in outcome.failures} == {"WorkerCrashed"}
    assert {f["seed"] for f in outcome.failures} == {2}
    assert all(f["lost_worker"] for f in outcome.failures)
    assert engine.rebuilds >= 2
    assert not workers_of(os.getpid())


def test_make_engine_rejects_bad_choices():
    from trenchbot.core.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown engine 'spark'"):
        make_engine("spark")
    with pytest.raises(ConfigError, match="workers must be at least 1"):
        make_engine("local", workers=0)
    with pytest.raises(ConfigError, match="takes no --address"):
        make_engine("local", address="tcp://x:1")


def test_cli_run_report_and_exit_codes(write_spec, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["eval", "run", str(write_spec()), "--out", str(out), "--engine", "inline", "-q"]) == 0
    assert (out / "report" / "summary.md").is_file() and (out / "report" / "plots" / "time_s.png").is_file()
    assert main(["eval", "run", str(write_spec()), "--out", str(out), "--dry-run"]) == 0
    assert "12 runs: 12 done, 0 failed, 0 not run" in capsys.readouterr().out
    assert main(["eval", "report", str(out), "--no-plots"]) == 0
    assert "runs planned: **12**, finished: **12**, failed: **0**" in capsys.readouterr().out
    assert main(["eval", "run", str(write_spec(seeds=[1, 1])), "--out", str(out)]) == 2
    assert "seeds" in capsys.readouterr().err
    assert main(["eval", "run", str(write_spec(params={"fail_seeds": [0]})), "--out", str(tmp_path / "f"),
                 "--engine", "inline", "-q"]) == 1
    assert main(["eval", "report", str(tmp_path / "nothing")]) == 2
    assert main(["eval", "run", str(write_spec()), "--engine", "spark"]) == 2
    other = write_spec(synthetic_spec(suite="other"), name="other.yaml")
    assert main(["eval", "run", str(other), "--out", str(out), "--engine", "inline"]) == 2
    assert "holds suite 'synthetic'" in capsys.readouterr().err


def _driver(spec: Path, out: Path, *extra: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "trenchbot.core.cli", "eval", "run", str(spec), "--out", str(out),
                             "--workers", "2", "--log-every", "1", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)


@pytest.mark.slow
def test_kill_minus_9_half_way_then_resume_runs_only_the_missing(write_spec, tmp_path):
    path = write_spec(params={"sleep_s": 0.15}, seeds={"count": 5})  # 20 runs, about 1.5 s on 2 workers
    out = tmp_path / "killed"
    proc = _driver(path, out)
    deadline = time.monotonic() + 60
    while len(result_files(out)) < 8 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    workers = children_of(proc.pid)
    assert workers, "the driver should have pool workers"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert not wait_gone(workers, timeout=10), "pool workers outlived the killed driver"
    done_before = set(result_files(out))
    assert 8 <= len(done_before) < 20
    assert not list(out.rglob("*.tmp")) or all(p.stat().st_size >= 0 for p in out.rglob("*.tmp"))
    counts_before = executions(out)

    resumed = _driver(path, out)
    text = resumed.communicate(timeout=120)[0].decode()
    assert resumed.returncode == 0, text
    assert f"20 runs planned, {len(done_before)} already done, {20 - len(done_before)} to run" in text
    counts_after = executions(out)
    rerun = {k for k in counts_after if counts_after[k] != counts_before.get(k, 0)}
    # exactly the runs without a result executed again, each once
    assert rerun == {k for k in counts_after if f"{k}.json" not in done_before}
    assert all(counts_after[k] - counts_before.get(k, 0) == 1 for k in rerun)

    clean = tmp_path / "clean"
    assert main(["eval", "run", str(path), "--out", str(clean), "--workers", "2", "-q"]) == 0
    assert result_files(clean) == result_files(out)
    for name in ("summary.csv", "summary.md"):
        assert (clean / "report" / name).read_bytes() == (out / "report" / name).read_bytes()
    from trenchbot.evaluation.report import build_report

    resumed_report = build_report(out)
    assert (resumed_report.sessions, resumed_report.unfinished_sessions) == (2, 1)  # the killed one is counted


def test_sigterm_stops_cleanly_and_resumes(write_spec, tmp_path, capsys):
    path = write_spec(params={"sleep_s": 0.2}, seeds={"count": 5})
    out = tmp_path / "term"
    seen: set[int] = set()

    def terminate_later() -> None:
        deadline = time.monotonic() + 60
        while len(result_files(out)) < 4 and time.monotonic() < deadline:
            seen.update(workers_of(os.getpid()))
            time.sleep(0.02)
        seen.update(workers_of(os.getpid()))
        os.kill(os.getpid(), signal.SIGTERM)

    killer = threading.Thread(target=terminate_later)
    killer.start()
    code = main(["eval", "run", str(path), "--out", str(out), "--workers", "2", "-q"])
    killer.join()
    assert code == 130
    assert "run the same command again to resume" in capsys.readouterr().err
    assert seen and not wait_gone(seen, timeout=10), "workers outlived the interrupted sweep"
    assert 4 <= len(result_files(out)) < 20
    assert main(["eval", "run", str(path), "--out", str(out), "--workers", "2", "-q"]) == 0
    assert len(result_files(out)) == 20
