"""A run killed with SIGKILL leaves an operator.rrd without its footer; ``trenchbot report`` repairs it.

The mission runs in a child process with an endless duration; it is killed once the recording and
the record on disk have grown (the periodic flush), so nothing here waits on the wall clock beyond a
generous limit for a stuck child.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from trenchbot.plugins.observers.rerun_serving import repair_recording, rerun_cli, verify_recording
from typer.testing import CliRunner

pytest.importorskip("rerun", reason="rerun-sdk not installed")
pytestmark = pytest.mark.skipif(rerun_cli() is None, reason="the rerun CLI (from rerun-sdk) is not installed")

HERE = Path(__file__).parent
CHILD = """
import json, sys
sys.path.insert(0, {here!r})
from inspection_support import inspection_profile, registry_with_fakes
from trenchbot.core.profile import validate_profile
from trenchbot.core.runtime import Runtime

env = {{"gas": [["CH4", 3.0, 8.0, 0.8]], "hot_spots": [[2.0, 30.0, 0.5]], "depth": True}}
mission = {{"length_m": 1000.0, "return_to_start": False}}
registry = registry_with_fakes()
profile = inspection_profile(env, mission, duration=1.0e6, seed={seed})
profile["observers"]["view"] = {{"type": "operator-view", "params": {{"serve": False, "flush_every_s": 0.2}}}}
Runtime(validate_profile(profile, registry=registry), registry=registry, output_dir={out!r}).run()
"""


def killed_run(out: Path, seed: int, min_bytes: int) -> Path:
    """Start the mission, SIGKILL it once operator.rrd has ``min_bytes`` on disk; returns the .rrd."""
    rrd = out / "inspection" / "operator.rrd"
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(here=str(HERE), out=str(out), seed=seed)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300  # only for a child that never gets going
        while not (rrd.is_file() and rrd.stat().st_size >= min_bytes):
            if child.poll() is not None:
                pytest.fail(f"the mission ended by itself ({child.returncode}): {child.stderr.read()[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"{rrd} did not reach {min_bytes} bytes")
            time.sleep(0.1)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
        if child.stderr:
            child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    return rrd


@pytest.mark.parametrize(("seed", "min_bytes"), [(3, 60_000), (11, 250_000)])
def test_a_killed_runs_recording_is_repaired_by_report(tmp_path: Path, seed: int, min_bytes: int) -> None:
    rrd = killed_run(tmp_path, seed, min_bytes)
    ok, detail = verify_recording(rrd)
    assert not ok and "footer" in detail.lower(), detail  # what a killed run leaves
    from trenchbot.core.cli import build_app

    result = CliRunner().invoke(build_app(), ["report", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert f"recording: {rrd} repaired" in result.output, result.output
    assert "partial" in result.output
    ok, detail = verify_recording(rrd)
    assert ok, detail
    printed = subprocess.run([rerun_cli() or "rerun", "rrd", "print", str(rrd)], capture_output=True, text=True,
                             timeout=120)
    text = printed.stdout + printed.stderr
    for entity in ("/plots/gas/ch4/value", "/plots/temperature/ir_max", "/map/robot", "/status"):
        assert entity in text, entity
    lines = (tmp_path / "inspection" / "record.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["type"] == "meta"
    again = CliRunner().invoke(build_app(), ["report", str(tmp_path)])  # a verified file is left alone
    assert again.exit_code == 0 and "repaired" not in again.output
    assert not list(rrd.parent.glob(".*.rrd"))  # no temporary file left behind


def test_a_file_that_is_not_a_recording_is_reported_not_replaced(tmp_path: Path) -> None:
    bogus = tmp_path / "operator.rrd"
    bogus.write_bytes(b"not an rrd file at all\n" * 10)
    fix = repair_recording(bogus)
    assert fix.status == "failed" and fix.detail
    assert bogus.read_bytes() == b"not an rrd file at all\n" * 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["operator.rrd"]
