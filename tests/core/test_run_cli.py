"""`trenchbot run`: outputs, reproducibility, and clean stops on signals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import yaml


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "trenchbot.core.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_run_writes_resolved_profile_and_summary(tmp_path):
    out = tmp_path / "run"
    result = run_cli("run", "loopback", "--duration", "3", "--seed", "5", "--out", str(out), "-q")
    assert result.returncode == 0, result.stderr
    profile = yaml.safe_load((out / "profile.yaml").read_text())
    assert profile["seed"] == 5 and profile["mission"]["duration_s"] == 3
    assert profile["devices"]["lidar"]["params"]["beams"] == 720  # defaults are written out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert summary["messages"]["lidar"] == 30 and summary["messages"]["imu"] == 600


def test_same_seed_same_run(make_runtime):
    def scans(seed: int) -> list[float]:
        runtime = make_runtime("loopback", [f"seed={seed}", "mission.duration_s=1"])
        runtime.build()
        lidar = runtime.instances["lidar"]
        seen: list[float] = []
        original = lidar.scan

        def spy(stamp):
            scan = original(stamp)
            seen.append(float(scan.ranges[100]))
            return scan

        lidar.scan = spy
        assert runtime.run().status == "completed"
        assert len(seen) == 10
        return seen

    assert scans(1) == scans(1)
    assert scans(1) != scans(2)


def _start_wall_run(tmp_path):
    out = tmp_path / "wall"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "trenchbot.core.cli", "run", "loopback", "--set", "clock=wall",
         "--duration", "60", "--out", str(out), "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    deadline = time.monotonic() + 60
    while not (out / "profile.yaml").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "run did not start"
        time.sleep(0.05)
    time.sleep(1.5)
    return proc, out


def _wait(proc, timeout=30):
    """communicate(), but a run that does not end is killed (it must not outlive its test) and failed."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"the run did not end within {timeout} s of the signal; stderr:\n{err[-2000:]}") from None


def test_ctrl_c_stops_cleanly_and_reports_interrupted(tmp_path):
    proc, out = _start_wall_run(tmp_path)
    proc.send_signal(signal.SIGINT)
    _, err = _wait(proc)
    assert proc.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert 1.0 < summary["sim_time_s"] < 30
    assert summary["shutdown_errors"] == []


def test_sigterm_stops_cleanly(tmp_path):
    proc, out = _start_wall_run(tmp_path)
    proc.send_signal(signal.SIGTERM)
    _wait(proc)
    assert proc.returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "stopped"


def test_unwritable_output_folder_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = run_cli("run", "loopback", "--duration", "1", "--out", str(blocker / "run"), "-q")
    assert result.returncode == 2
    assert "cannot write the run's output folder" in result.stderr
    assert "Traceback" not in result.stderr
