"""The fakes' ``link`` symlink: never put over an existing path, always removed when the fake goes."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.sensors.chassis.fake import FakeChassis
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar
from trenchbot.plugins.sensors.serial_link import SerialLink

CLI = [sys.executable, "-c", "import sys; from trenchbot.core.cli import main; sys.exit(main())"]


def test_an_existing_file_is_refused_naming_it_and_left_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "ttyLIDAR"
    path.write_text("my notes\n")
    fake = FakeRplidar(link=path)
    with pytest.raises(ConfigError, match=str(path)):
        fake.start()
    assert path.read_text() == "my notes\n" and not fake.plugged
    fake.stop()
    assert path.read_text() == "my notes\n"


@pytest.mark.parametrize("target", ["/dev/pts/999", "elsewhere"])
def test_an_existing_symlink_that_is_not_the_fakes_is_left_alone(tmp_path: Path, target: str) -> None:
    path = tmp_path / "ttyACM9"
    path.symlink_to(target)
    with pytest.raises(ConfigError, match="already exists"):
        FakeChassis(link=path).start()
    assert path.is_symlink() and os.readlink(path) == target


def test_the_link_follows_the_pty_through_unplug_and_goes_with_the_fake(tmp_path: Path) -> None:
    path = tmp_path / "ttyACM0"
    fake = FakeChassis(link=path).start()
    try:
        assert os.readlink(path) == fake._slave_name
        link = SerialLink(str(path))  # the host opens the stable path
        link.close()
        fake.unplug()
        assert not path.exists() and not path.is_symlink()
        fake.replug()
        assert os.readlink(path) == fake._slave_name
    finally:
        fake.stop()
    assert not path.is_symlink()


def test_a_path_put_in_place_of_the_link_is_not_removed(tmp_path: Path) -> None:
    path = tmp_path / "ttyUSB7"
    fake = FakeChassis(link=path).start()
    path.unlink()
    path.write_text("someone else's file\n")
    fake.stop()
    assert path.read_text() == "someone else's file\n"


def _serve(link: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*CLI, "probe", "fake", "lidar", "--link", str(link), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _first_line(proc: subprocess.Popen[str], timeout: float = 60.0) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        proc.kill()
        pytest.fail(f"probe fake printed nothing within {timeout} s")
    return proc.stdout.readline()


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_probe_fake_removes_its_link_when_it_is_signalled(tmp_path: Path, sig: signal.Signals) -> None:
    path = tmp_path / "ttyLIDAR"
    proc = _serve(path)
    try:
        hello = json.loads(_first_line(proc))
        assert hello == {"device": "lidar", "port": str(path)} and path.is_symlink()
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    assert not path.is_symlink() and not path.exists()


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_probe_fake_refuses_an_existing_path_with_one_line(tmp_path: Path) -> None:
    path = tmp_path / "ttyLIDAR"
    path.write_bytes(b"\x00keep")
    proc = _serve(path, "--seconds", "5")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and str(path) in err and "already exists" in err
    assert path.read_bytes() == b"\x00keep"


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_probe_fake_records_what_it_sent_for_probe_lidar_against(tmp_path: Path) -> None:
    path, record = tmp_path / "ttyLIDAR", tmp_path / "sent.jsonl"
    proc = _serve(path, "--speedup", "5", "--stray-rate", "0.005", "--seed", "4", "--record", str(record))
    try:
        _first_line(proc)
        done = subprocess.run([*CLI, "probe", "lidar", "--port", str(path), "--scans", "5", "--spinup", "0",
                               "--timeout", "10", "--against", str(record)], capture_output=True, text=True, timeout=90)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    assert done.returncode == 0, done.stderr
    *scans, summary = (json.loads(line) for line in done.stdout.splitlines())
    assert [s["scan"] for s in scans] == list(range(5)) and summary["scans"] == 5
    assert summary["held_min"] >= 0.9 and summary["never_sent_fraction"] <= 0.01
    assert not path.is_symlink()


def test_fault_and_rate_options_are_checked(tmp_path: Path) -> None:
    from trenchbot.plugins.sensors.probe import parse_fault_option, serve_fake

    assert parse_fault_option("garbage:2:1:0.3") == {"kind": "garbage", "at_s": 2.0, "for_s": 1.0, "rate": 0.3}
    with pytest.raises(ConfigError, match="KIND:AT_S:FOR_S"):
        parse_fault_option("silence:2")
    with pytest.raises(ConfigError, match="at_s must be a number"):
        parse_fault_option("silence:soon:1")
    with pytest.raises(ConfigError, match=r"--fault\.0\.kind"):
        serve_fake("lidar", None, 0.1, 1.0, faults=["melt:1:1"])
    with pytest.raises(ConfigError, match="stray-rate"):
        serve_fake("lidar", None, 0.1, 1.0, stray_rate=2.0)
    t0 = time.monotonic()
    serve_fake("chassis", str(tmp_path / "c"), 0.2, 1.0, faults=["silence:0:0.1"])
    assert time.monotonic() - t0 < 30 and not (tmp_path / "c").is_symlink()


def test_an_io_thread_that_outlives_unplug_keeps_its_descriptors_from_the_next_fake() -> None:
    """unplug() waits 2 s for the I/O thread; on a loaded machine it may still be running then. Its
    descriptors must stay open until it ends: closed under it, their numbers went to the next fake's
    pty, and the old thread read that host's bytes."""
    old = FakeChassis().start()
    thread = old._thread
    assert thread is not None
    ends = (old._master, old._slave)
    with old._lock:  # the I/O thread cannot finish its turn: unplug()'s join gives up after 2 s
        old.unplug()
        assert thread.is_alive()
        new = FakeChassis().start()
        assert {new._master, new._slave}.isdisjoint(ends)
    try:
        thread.join(10.0)
        assert not thread.is_alive()
        for fd in ends:  # closed by the old thread as it ended
            assert fd is not None
            with pytest.raises(OSError):
                os.fstat(fd)
        link = SerialLink(new.port)
        try:
            from trenchbot.plugins.sensors.chassis.driver import ChassisClient

            assert ChassisClient(link, timeout=5.0).request_info().protocol == 1
        finally:
            link.close()
    finally:
        new.stop()
