"""profiles/robot.yaml: valid without hardware; running it without the devices fails fast naming device and port."""

from __future__ import annotations

import os
import time

import pytest
from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime

pytestmark = pytest.mark.timeout(180)  # loading profiles imports every plugin package


def test_robot_profile_checks_without_hardware() -> None:
    profile = load_profile("robot")
    assert profile.clock == "wall" and profile.chassis == "chassis"
    types = {iid: spec.type for iid, spec in profile.devices.items()}
    assert types == {"lidar": "rplidar", "imu": "mpu6050", "depth": "astra-depth", "chassis": "chassis-serial",
                     "env": "env-modbus"}
    assert profile.devices["imu"].params["rate_hz"] == 200.0


@pytest.mark.skipif(os.path.exists("/dev/ttyUSB0"), reason="a serial adapter is plugged in at /dev/ttyUSB0")
def test_running_the_robot_without_devices_fails_in_seconds_naming_device_and_port(tmp_path) -> None:
    profile = load_profile("robot")
    t0 = time.monotonic()
    summary = Runtime(profile, output_dir=tmp_path).run()
    assert time.monotonic() - t0 < 5.0
    assert summary.status == "error"
    assert summary.error is not None and "lidar" in summary.error and "/dev/ttyUSB0" in summary.error


def test_the_robot_pipeline_runs_on_the_real_drivers_against_the_fakes(tmp_path) -> None:
    """robot-fakes: the robot profile with every device replaced by its byte-exact fake (ptys, fake I2C)."""
    profile = load_profile("robot-fakes", ["mission.duration_s=2.0"])
    summary = Runtime(profile, output_dir=tmp_path).run()
    assert summary.status == "completed", summary.error
    counts = summary.messages
    assert counts["imu"] > 150  # ~200 Hz for 2 s (a starved FIFO overflows and is reset, as on the chip)
    assert counts["lidar"] >= 10  # ~10 revolutions per second
    assert counts["chassis"] >= 50 and counts["depth"] >= 20 and counts["env"] >= 7
    assert counts["pseudo-laser"] >= 20 and counts["fusion"] >= 10  # depth -> pseudo-laser, fused with each scan
