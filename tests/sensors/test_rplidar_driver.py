"""The rplidar driver against the pty fake: bring-up sequence, health/RESET, motor control, geometry, reconnection."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from trenchbot.core.clock import WallClock
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError
from trenchbot.core.messages import LaserScan
from trenchbot.core.profile import Mount, RobotSpec
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.driver import RplidarDevice
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar, corridor_scene
from trenchbot.plugins.sensors.serial_link import SerialLink

from .helpers import drain, wait_for

FAST = {"motor_spinup_s": 0.0, "reset_settle_s": 0.05, "response_timeout_s": 0.5, "min_points": 10}


def start(fakes: list[Any], **kwargs: Any) -> FakeRplidar:
    fake = FakeRplidar(speedup=kwargs.pop("speedup", 5), **kwargs).start()
    fakes.append(fake)
    return fake


def lidar(ctx: RuntimeContext, port: str, **params: Any) -> RplidarDevice:
    return RplidarDevice({"port": port, **FAST, **params}, context=ctx, instance_id="lidar")


def test_bring_up_follows_the_manual_sequence(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes)
    dev = lidar(wall_context, fake.port)
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 2)
        cmds = [r.cmd for r in fake.requests]
        # STOP first, then info, health, accessory-board flag, motor PWM, scan
        assert cmds[:6] == [p.CMD_STOP, p.CMD_GET_INFO, p.CMD_GET_HEALTH, p.CMD_GET_ACC_BOARD_FLAG,
                            p.CMD_SET_MOTOR_PWM, p.CMD_SCAN]
        assert dev.motor_mode == "pwm" and fake.pwm_history[0] == p.DEFAULT_MOTOR_PWM
        assert dev.info is not None and dev.info.firmware == "1.29"
    finally:
        dev.close()
    wait_for(lambda: fake.requests[-1].cmd == p.CMD_SET_MOTOR_PWM)
    assert fake.requests[-2].cmd == p.CMD_STOP and fake.pwm_history[-1] == 0  # STOP, then motor off


def test_protection_stop_is_reset_and_scanning_proceeds(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes, health=p.Health(p.STATUS_ERROR, 0x0102))
    dev = lidar(wall_context, fake.port)
    try:
        dev.setup()
        assert fake.resets == 1 and dev.health == p.Health(p.STATUS_OK, 0)
        drain(dev, lambda got: len(got) >= 1)
    finally:
        dev.close()


def test_a_lasting_protection_stop_is_refused_naming_the_port(fakes: list[Any]) -> None:
    fake = start(fakes, health=p.Health(p.STATUS_ERROR, 0x0102), reset_clears_error=False)
    dev = lidar(RuntimeContext(), fake.port)
    with pytest.raises(DeviceError, match=r"health is 'error' \(code 0x0102\) even after RESET"):
        dev.configure()
    dev.close()


def test_stale_nodes_from_a_killed_session_are_flushed(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes)
    killed = SerialLink(fake.port)  # a script that started a scan and died without STOP
    killed.write(p.motor_pwm_request(660) + p.encode_request(p.CMD_SCAN))
    # nodes wait in the pty for a host that never reads them (how many fit depends on the kernel's buffer)
    wait_for(lambda: fake.scanning and len(fake.revolutions) >= 1)
    killed.close()
    dev = lidar(wall_context, fake.port)
    try:
        dev.setup()  # GET_INFO would fail on stale nodes without STOP + flush
        drain(dev, lambda got: len(got) >= 1)
    finally:
        dev.close()


def test_dtr_motor_line_is_tolerated_on_ports_without_modem_lines(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes, pwm_supported=False, motor_required=False)
    dev = lidar(wall_context, fake.port, motor_control="auto")
    try:
        dev.setup()
        assert dev.motor_mode == "dtr" and dev.client is not None and dev.client.dtr_works is False
        drain(dev, lambda got: len(got) >= 1)
    finally:
        dev.close()


@pytest.mark.parametrize("mode", ["standard", "express"])
def test_scans_are_counter_clockwise_in_base_link(mode: str, fakes: list[Any]) -> None:
    """Walls at lidar-frame y = +0.7 (left) and -0.3 (right); the mount turns the lidar 90 deg left."""
    fake = start(fakes, scene=corridor_scene(width_m=1.0, offset_m=0.2), dropout=0.0, noise_mm=0.0)
    robot = RobotSpec(sensors={"lidar": Mount(x=0.1, yaw_deg=90.0)})
    ctx = RuntimeContext(robot=robot, clock=WallClock())
    dev = lidar(ctx, fake.port, mode=mode)
    try:
        dev.setup()
        scans = drain(dev, lambda got: len(got) >= 2)
    finally:
        dev.close()
    scan: LaserScan = scans[-1]
    assert scan.header.frame_id == "base_link" and scan.ranges.size == 720
    pts = scan.points()
    assert len(pts) > 100
    # lidar-frame y = +0.7 / -0.3 becomes base-frame x = 0.1 - 0.7 = -0.6 / 0.1 + 0.3 = 0.4
    near_left = np.abs(pts[:, 0] + 0.6) < 0.02
    near_right = np.abs(pts[:, 0] - 0.4) < 0.02
    assert np.mean(near_left | near_right) > 0.95
    assert near_left.sum() > 10 and near_right.sum() > 10


def test_scan_matches_the_sent_points(fakes: list[Any]) -> None:
    fake = start(fakes, dropout=0.0)
    ctx = RuntimeContext(robot=RobotSpec(sensors={"lidar": Mount()}), clock=WallClock())
    dev = lidar(ctx, fake.port, frame="laser", range_max=20.0)
    try:
        dev.setup()
        scans = drain(dev, lambda got: len(got) >= 3)
    finally:
        dev.close()
    sent = fake.complete_revolutions()[0]
    angles = -np.radians(np.array(sent.angles_deg))
    r = np.array(sent.distances_mm) / 1000.0
    keep = r >= 0.15
    expected = np.sort(np.round(np.degrees(np.arctan2(np.sin(angles[keep]), np.cos(angles[keep]))) * 2) % 720)
    got_scan = scans[0]
    got = np.sort(np.round(np.degrees(got_scan.angles[got_scan.valid_mask]) * 2) % 720)
    want = np.unique(expected)
    assert len(got) == len(want) and np.max(np.abs(got - want)) <= 1  # same slots (ties at a slot edge may differ)
    assert got_scan.header.frame_id == "laser"


def test_reconnects_after_the_usb_adapter_comes_back(
    fakes: list[Any], wall_context: RuntimeContext, tmp_path: Path
) -> None:
    link = tmp_path / "ttyUSB-fake"
    fake = start(fakes, link=link)
    dev = lidar(wall_context, str(link), reconnect_timeout_s=5.0)
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 1)
        fake.unplug()
        assert not os.path.exists(link)
        wait_for(lambda: not dev.worker_alive or dev.reconnects == 0, timeout=1.0)
        fake.start()  # plugged back in: a new pty behind the same path
        wait_for(lambda: dev.reconnects == 1, timeout=5.0)
        dev.read(math.inf)
        after = drain(dev, lambda got: len(got) >= 2)
        assert all(isinstance(s, LaserScan) for s in after)
    finally:
        dev.close()


def test_no_data_restarts_the_scan_then_times_out(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes)
    dev = lidar(wall_context, fake.port, no_data_timeout_s=0.3)
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 1)
        fake.motor_required = True
        fake.pwm_supported = False  # the driver's PWM commands no longer reach a motor...
        fake.motor_pwm = 0  # ...which stops
        with pytest.raises(DeviceError, match="no revolution"):
            drain(dev, lambda got: False, timeout=4.0)
        assert dev.restarts == 1
    finally:
        dev.close()
