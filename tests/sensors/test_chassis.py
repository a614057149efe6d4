"""Chassis controller: protocol v1 codec, the board's and the host's watchdogs, odometry from encoder counts."""

from __future__ import annotations

import logging
import math
import struct
import time
from typing import Any

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError, ProtocolError
from trenchbot.core.messages import TrackCommand, WheelOdometry
from trenchbot.plugins.sensors.chassis import protocol as p
from trenchbot.plugins.sensors.chassis.driver import SerialChassis
from trenchbot.plugins.sensors.chassis.fake import FakeChassis
from trenchbot.plugins.sensors.chassis.odometry import TrackOdometry, tick_delta
from trenchbot.plugins.sensors.serial_link import SerialLink

from .helpers import drain, wait_for


def test_frames_have_the_documented_layout() -> None:
    assert p.crc16_ccitt(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value
    frame = p.set_speed(100, -100)
    assert frame[:4] == bytes.fromhex("aa 55 04 01") and frame[4:8] == struct.pack("<hh", 100, -100)
    assert struct.unpack("<H", frame[8:])[0] == p.crc16_ccitt(frame[2:8])
    assert p.stop().hex(" ")[:11] == "aa 55 00 02"
    status = p.Status(123456, -5, 2**31 - 1, 200, -200, p.FLAG_WATCHDOG, 24100)
    assert len(status.encode()) == 4 + 19 + 2
    (frame_back,) = p.FrameDecoder().feed(status.encode())
    assert p.decode_status(frame_back) == status
    with pytest.raises(ProtocolError, match="expected STATUS"):
        p.decode_status(p.Frame(p.INFO, bytes(13)))
    with pytest.raises(ProtocolError, match="payload of 3 bytes"):
        p.decode_status(p.Frame(p.STATUS, bytes(3)))
    with pytest.raises(ValueError):
        p.set_watchdog(10)


def test_decoder_resynchronises_after_a_bad_crc() -> None:
    good = p.Status(1, 2, 3, 4, 5, 0, 6).encode()
    bad = bytearray(good)
    bad[10] ^= 0x40
    decoder = p.FrameDecoder()
    frames = decoder.feed(b"\x55\xaa\xaa" + bytes(bad) + good[:5]) + decoder.feed(good[5:])
    assert [p.decode_status(f).board_ms for f in frames] == [1] and decoder.bad_crc == 1


def test_tick_differences_survive_counter_wrap() -> None:
    assert tick_delta(-(2**31) + 5, 2**31 - 5) == 10
    assert tick_delta(2**31 - 5, -(2**31) + 5) == -10


def test_odometry_integrates_straight_and_turning_motion() -> None:
    odo = TrackOdometry(ticks_per_m=1000, track_width=0.25)
    odo.update(0, 0, 0, 0.0)
    msg = odo.update(1000, 500, 500, 1.0)
    assert (msg.pose.x, msg.pose.y, msg.pose.yaw, msg.linear, msg.angular) == pytest.approx((0.5, 0, 0, 0.5, 0))
    # right track 0.25*pi/2 m further than the left: a quarter turn on the spot
    quarter = round(0.25 * math.pi / 2 / 2 * 1000)
    msg = odo.update(2000, 500 - quarter, 500 + quarter, 2.0)
    assert msg.pose.yaw == pytest.approx(math.pi / 2, abs=5e-3) and msg.pose.x == pytest.approx(0.5, abs=1e-3)
    assert msg.left_ticks == 500 - quarter


def start(fakes: list[Any], **kwargs: Any) -> FakeChassis:
    fake = FakeChassis(**kwargs).start()
    fakes.append(fake)
    return fake


def test_driver_configures_the_board_and_drives(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes, ticks_per_m=4000)
    dev = SerialChassis({"port": fake.port, "watchdog_ms": 250, "status_hz": 100}, context=wall_context)
    try:
        dev.setup()
        assert dev.info.ticks_per_m == 4000
        wait_for(lambda: fake.watchdog_ms == 250 and fake.status_hz == 100)
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            dev.send(TrackCommand(0.0, 0.2, 0.2))
            time.sleep(0.05)
        odo = drain(dev, lambda got: len(got) >= 5)
        dev.stop()
        wait_for(lambda: not fake.moving)
        odo += dev.read(math.inf)
        watchdogs = (dev.watchdog_stops, dev.board_watchdog_stops)
    finally:
        dev.close()
    assert watchdogs == (0, 0)  # commands kept coming, then an orderly stop: neither watchdog stopped anything
    assert all(isinstance(m, WheelOdometry) for m in odo)
    last = odo[-1]
    moved = fake.ticks[0] / 4000
    assert last.pose.x == pytest.approx(moved, abs=0.01) and 0.08 < last.pose.x < 0.13
    assert abs(last.pose.y) < 1e-6 and abs(last.pose.yaw) < 1e-6
    # speeds come from tick differences over host-stamped intervals: one late frame skews one sample
    moving = sorted(m.linear for m in odo if m.linear > 0.05)
    assert moving and moving[len(moving) // 2] == pytest.approx(0.2, abs=0.03)


def test_speeds_are_clamped_to_the_robot_limit(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes)
    dev = SerialChassis({"port": fake.port, "max_speed": 0.3}, context=wall_context)
    try:
        dev.setup()
        dev.send(TrackCommand(0.0, 5.0, -5.0))
        def sent() -> list[tuple[int, int]]:
            return [p.decode_set_speed(f) for f in fake.frames if f.kind == p.SET_SPEED]

        # the driver's keep-alive may send zero speeds before the command arrives: wait for a non-zero one
        wait_for(lambda: any(s != (0, 0) for s in sent()))
        moving = [s for s in sent() if s != (0, 0)]
        assert moving[0] == (300, -300)
        assert all(abs(left) <= 300 and abs(right) <= 300 for left, right in sent())
    finally:
        dev.close()


def test_board_watchdog_stops_the_tracks_when_commands_stop(fakes: list[Any]) -> None:
    fake = start(fakes, watchdog_ms=150)
    link = SerialLink(fake.port)
    try:
        link.write(p.set_speed(300, 300))  # a host that sends one command and dies
        wait_for(lambda: fake.moving, timeout=1.0)
        t0 = time.monotonic()
        wait_for(lambda: fake.target == [0.0, 0.0], timeout=1.0)
        assert 0.1 < time.monotonic() - t0 < 0.4
        wait_for(lambda: not fake.moving, timeout=1.0)
        assert fake.watchdog_trips == 1
        decoder = p.FrameDecoder()
        flags = wait_for(lambda: [p.decode_status(f).flags for f in decoder.feed(link.read()) if f.kind == p.STATUS])
        assert flags[-1] & p.FLAG_WATCHDOG
    finally:
        link.close()


def test_host_watchdog_sends_zero_when_the_runtime_goes_quiet(
    fakes: list[Any], wall_context: RuntimeContext, caplog: pytest.LogCaptureFixture
) -> None:
    fake = start(fakes, watchdog_ms=2000)  # the board alone would let the tracks run for 2 s
    dev = SerialChassis({"port": fake.port, "command_timeout_s": 0.2, "keepalive_hz": 20}, context=wall_context)
    try:
        dev.setup()
        with caplog.at_level(logging.WARNING, logger="trenchbot.sensors.chassis"):
            dev.send(TrackCommand(0.0, 0.3, 0.3))
            wait_for(lambda: fake.target == [300.0, 300.0], timeout=1.0)
            t0 = time.monotonic()
            wait_for(lambda: fake.target == [0.0, 0.0], timeout=1.5)
            assert time.monotonic() - t0 < 0.5
            time.sleep(0.5)  # stays quiet: still one stop, one log line
        assert fake.watchdog_trips == 0
        keepalives = [f for f in fake.frames if f.kind == p.SET_SPEED and p.decode_set_speed(f) == (300, 300)]
        assert len(keepalives) >= 2  # the last command was repeated while it was fresh
        assert (dev.watchdog_stops, dev.board_watchdog_stops) == (1, 0)
        report = dev.report()["chassis"]
        assert report["watchdog_stops"] == 1 and report["watchdog_s"] == 0.2 and len(report["watchdog_stop_times_s"]) == 1
        assert len([r for r in caplog.records if "watchdog stopped the tracks" in r.getMessage()]) == 1
        dev.send(TrackCommand(0.0, 0.3, 0.3))  # the next command re-arms it
        wait_for(lambda: dev.watchdog_stops == 2, timeout=1.5)
    finally:
        dev.close()


def test_a_board_watchdog_stop_while_the_host_commands_is_counted(fakes: list[Any], wall_context: RuntimeContext) -> None:
    # the keep-alive (1 Hz) is slower than the board's watchdog (150 ms): the board stops the tracks between
    # keep-alives although the host's command is still fresh
    fake = start(fakes, watchdog_ms=150)
    dev = SerialChassis({"port": fake.port, "watchdog_ms": 150, "command_timeout_s": 3.0, "keepalive_hz": 1.0},
                        context=wall_context)
    try:
        dev.setup()
        dev.send(TrackCommand(0.0, 0.2, 0.2))
        wait_for(lambda: dev.board_watchdog_stops >= 1, timeout=3.0)
        assert fake.watchdog_trips >= 1 and dev.watchdog_stops == 0
        assert dev.report()["chassis"]["board_watchdog_stops"] == dev.board_watchdog_stops
    finally:
        dev.close()


def test_send_before_activation_is_an_error_but_stop_is_not(fakes: list[Any]) -> None:
    fake = start(fakes)
    dev = SerialChassis({"port": fake.port}, context=RuntimeContext())
    try:
        dev.configure()
        with pytest.raises(DeviceError, match="not active"):
            dev.send(TrackCommand(0.0, 0.1, 0.1))
        dev.stop()
        wait_for(lambda: sum(f.kind == p.STOP for f in fake.frames) >= 2)
    finally:
        dev.close()


def test_board_nacks_what_it_does_not_understand(fakes: list[Any]) -> None:
    fake = start(fakes, status_hz=0)
    link = SerialLink(fake.port)
    try:
        link.write(p.encode_frame(0x33) + p.encode_frame(p.SET_SPEED, b"\x01") + p.encode_frame(p.SET_WATCHDOG, b"\x01\x00"))
        decoder = p.FrameDecoder()
        got: list[p.Frame] = []
        wait_for(lambda: len(got.__iadd__(decoder.feed(link.read()))) >= 3)
        assert [p.decode_nack(f) for f in got] == [(0x33, p.NACK_UNKNOWN_TYPE), (p.SET_SPEED, p.NACK_BAD_LENGTH),
                                                  (p.SET_WATCHDOG, p.NACK_OUT_OF_RANGE)]
    finally:
        link.close()
