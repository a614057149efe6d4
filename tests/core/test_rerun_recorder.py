"""The rerun recorder writes a recording that rerun's own CLI verifies."""

from __future__ import annotations

import shutil
import subprocess

import pytest

rerun = pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'trenchbot[rerun]')")


@pytest.mark.filterwarnings("error::rerun.error_utils.RerunWarning")
def test_loopback_run_is_recorded(make_runtime, tmp_path):
    runtime = make_runtime(
        "loopback",
        ["mission.duration_s=2", "observers.rec.type=rerun-recorder"],
        output_dir=tmp_path / "run",
    )
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    assert summary.observer_errors == []  # a RerunWarning (bad data) is an error here
    rrd = tmp_path / "run" / "recording.rrd"
    assert summary.as_dict()["recording"] == str(rrd)
    assert rrd.stat().st_size > 10_000
    recorder = runtime.instances["rec"]
    assert recorder.logged >= 20 + 20 + 400 // 10  # scans, slam poses, decimated IMU
    cli = shutil.which("rerun")
    if cli:
        out = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
