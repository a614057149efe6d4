"""The rerun recorder: a recording that rerun's own CLI verifies, a size budget, live serving on loopback."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

rerun = pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'trenchbot[rerun]')")
sys.path.insert(0, str(Path(__file__).parents[1] / "inspection"))

from proc_sockets import listeners  # noqa: E402
from trenchbot.plugins.observers.rerun_serving import rerun_cli  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
    assert recorder.logged >= 10 + 20 + 400 // 10  # scans at 5 Hz (the budget), slam poses, decimated IMU
    cli = shutil.which("rerun")
    if cli:
        out = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("seconds", [2, 5])
def test_the_budget_decimates_scans_and_full_rate_keeps_them(make_runtime, tmp_path, seconds):
    counts = {}
    for full in (False, True):
        runtime = make_runtime("loopback", [f"mission.duration_s={seconds}", "observers.rec.type=rerun-recorder",
                                            f"observers.rec.params.full_rate={str(full).lower()}"],
                               output_dir=tmp_path / f"run-{full}")
        assert runtime.run().status == "completed"
        counts[full] = runtime.instances["rec"].logged
    scans = runtime.summary.messages["lidar"]  # 10 Hz; the budget keeps 5 Hz
    assert counts[True] - counts[False] == pytest.approx(scans / 2, abs=2)


def test_the_live_stream_is_served_on_loopback_and_received(make_runtime, tmp_path):
    """``serve: true``: the gRPC server is up on 127.0.0.1 and a rerun client receives the stream."""
    cli = rerun_cli()
    if cli is None:
        pytest.skip("the rerun CLI (from rerun-sdk) is not installed")
    grpc, web = free_port(), free_port()
    runtime = make_runtime("loopback", ["mission.duration_s=3", "observers.rec.type=rerun-recorder",
                                        "observers.rec.params.serve=true", f"observers.rec.params.grpc_port={grpc}",
                                        f"observers.rec.params.web_port={web}"], output_dir=tmp_path / "run")
    checked: dict[str, object] = {}

    def progress(elapsed: float, total: float) -> None:
        if checked:
            return
        checked["listeners"] = {(s.address, s.port) for s in listeners(os.getpid())}
        url = runtime.instances["rec"].url
        client = subprocess.Popen([cli, "--connect", url, "--test-receive"], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []

        def read() -> None:
            assert client.stderr is not None
            for line in client.stderr:
                lines.append(line)
                if "Received first message" in line:
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(timeout=120)  # the run waits here: the server cannot go away meanwhile
        client.kill()
        client.wait(timeout=10)
        checked["received"] = any("Received first message" in line for line in lines)
        checked["client"] = "".join(lines[-5:])

    summary = runtime.run(progress=progress)
    assert summary.status == "completed", summary.error
    assert ("127.0.0.1", grpc) in checked["listeners"] and ("127.0.0.1", web) in checked["listeners"]
    assert all(address == "127.0.0.1" for address, _ in checked["listeners"]), checked["listeners"]
    assert checked["received"], checked["client"]
    report = summary.as_dict()
    assert report["recording_url"] == f"rerun+http://127.0.0.1:{grpc}/proxy"
    assert report["recording_web_viewer"] == f"http://127.0.0.1:{web}"
    assert (tmp_path / "run" / "recording.rrd").stat().st_size > 10_000
