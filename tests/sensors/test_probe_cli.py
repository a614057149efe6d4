"""``trenchbot probe``: against the fakes on ptys it prints exactly what they sent; no answer -> one line, exit 1."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest
from trenchbot.core.cli import main
from trenchbot.plugins.sensors.chassis.fake import FakeChassis
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar

# the first CLI call imports every plugin package (numba compiles included): allow for a loaded machine
pytestmark = pytest.mark.timeout(180)


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("mode", ["standard", "express"])
def test_probe_lidar_prints_exactly_the_points_the_fake_sent(
    mode: str, fakes: list[Any], capsys: pytest.CaptureFixture[str]
) -> None:
    fake = FakeRplidar(speedup=5).start()
    fakes.append(fake)
    rc, out, _ = run(capsys, "probe", "lidar", "--port", fake.port, "--mode", mode, "--scans", "3", "--spinup", "0")
    assert rc == 0
    lines = [json.loads(line) for line in out.splitlines()]
    sent = [rev.as_json() for rev in fake.complete_revolutions()[:3]]
    assert len(lines) == 3 and lines == sent
    for line in lines:
        assert set(line) == {"angles_deg", "ranges_m", "qualities"}
        assert all(r > 0 for r in line["ranges_m"])  # invalid (zero-distance) points are left out
        assert line["angles_deg"] == sorted(line["angles_deg"])  # the device's own clockwise degrees
    assert sum(len(rev.angles_deg) for rev in fake.complete_revolutions()[:3]) > sum(len(x["angles_deg"]) for x in lines)


def test_probe_lidar_info_is_one_json_object(fakes: list[Any], capsys: pytest.CaptureFixture[str]) -> None:
    fake = FakeRplidar().start()
    fakes.append(fake)
    rc, out, _ = run(capsys, "probe", "lidar", "--port", fake.port, "--info")
    assert rc == 0
    info = json.loads(out)
    assert {k: info[k] for k in ("model", "firmware", "hardware", "serial_number")} == {
        "model": "0x28", "firmware": "1.29", "hardware": 2, "serial_number": "101112131415161718191A1B1C1D1E1F"}
    assert info["health"]["status"] == "good"


def test_probe_lidar_fails_with_one_line_when_nothing_answers(fakes: list[Any], capsys: pytest.CaptureFixture[str]) -> None:
    fake = FakeRplidar().start()
    fakes.append(fake)
    fake.faults.silent = True
    rc, out, err = run(capsys, "probe", "lidar", "--port", fake.port, "--info", "--timeout", "0.3")
    assert rc == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "did not answer GET_INFO" in err and fake.port in err
    rc, _, err = run(capsys, "probe", "lidar", "--port", "/dev/trenchbot-none")
    assert rc == 1 and "cannot open serial port '/dev/trenchbot-none'" in err


def test_probe_chassis_prints_info_and_status(fakes: list[Any], capsys: pytest.CaptureFixture[str]) -> None:
    fake = FakeChassis().start()
    fakes.append(fake)
    rc, out, _ = run(capsys, "probe", "chassis", "--port", fake.port, "--samples", "3", "--json")
    assert rc == 0
    lines = [json.loads(line) for line in out.splitlines()]
    assert lines[0]["ticks_per_m"] == 4000 and lines[0]["protocol"] == 1
    assert len(lines) == 4 and all("left_ticks" in line for line in lines[1:])


def test_probe_env_prints_identity_and_readings(fakes: list[Any], capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("minimalmodbus")
    from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard

    fake = FakeEnvBoard(noise=0.0).start()
    fakes.append(fake)
    rc, out, _ = run(capsys, "probe", "env", "--port", fake.port, "--json")
    assert rc == 0
    identity, reading = (json.loads(line) for line in out.splitlines())
    assert identity["device_id"] == "0x5445"
    assert reading["O2_pct_vol"] == 20.9 and reading["faults"] == []


def test_probe_depth_without_openni_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    rc, _, err = run(capsys, "probe", "depth", "--redist", str(tmp_path))
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "libOpenNI2.so" in err
    rc, out, _ = run(capsys, "probe", "depth", "--fake", "--frames", "1", "--json")
    assert rc == 0 and json.loads(out.splitlines()[1])["valid_fraction"] > 0.8


@pytest.mark.slow
def test_the_console_script_probes_a_fake_lidar(fakes: list[Any]) -> None:
    fake = FakeRplidar(speedup=5).start()
    fakes.append(fake)
    cmd = [sys.executable, "-c", "import sys; from trenchbot.core.cli import main; sys.exit(main())",
           "probe", "lidar", "--port", fake.port, "--scans", "2", "--spinup", "0"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert [json.loads(line) for line in done.stdout.splitlines()] == [r.as_json() for r in fake.complete_revolutions()[:2]]


def test_probe_imu_on_the_fake_chip_and_on_a_missing_bus(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "probe", "imu", "--fake", "--fifo", "--samples", "5", "--calibrate", "10", "--json")
    assert rc == 0
    header, *samples = (json.loads(line) for line in out.splitlines())
    assert header["who_am_i"] == "0x68" and header["rate_hz"] == 200.0 and len(samples) == 5
    assert samples[-1]["accel_m_s2"][2] == pytest.approx(9.81, abs=0.1)
    rc, _, err = run(capsys, "probe", "imu", "--bus", "/dev/i2c-trenchbot-none")
    assert rc == 1 and "cannot open I2C bus /dev/i2c-trenchbot-none" in err
