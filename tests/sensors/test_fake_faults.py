"""Scheduled faults in the byte-exact fakes: silence, garbage, disconnect, freeze (``faults:`` in params).

The schedule runs on the fake's ``clock``; these tests pass a clock they move by hand, so a fault
begins and ends when the test says, whatever the load on the machine. Everything the fakes do
with the bytes is checked from the host's side of the pty.
"""

from __future__ import annotations

import errno
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from trenchbot.core.clock import WallClock
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, DeviceDisconnected, DeviceTimeout
from trenchbot.core.messages import LaserScan
from trenchbot.plugins.sensors.chassis import protocol as cp
from trenchbot.plugins.sensors.chassis.driver import ChassisClient
from trenchbot.plugins.sensors.chassis.fake import ChassisFakePty, FakeChassis
from trenchbot.plugins.sensors.mpu6050 import registers as r
from trenchbot.plugins.sensors.mpu6050.fake import FakeMpu6050Bus
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.driver import RplidarDevice
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar, RplidarFakePty
from trenchbot.plugins.sensors.serial_link import SerialLink

from .helpers import drain, wait_for


class Closing:
    """Closes a serial link at the ``fakes`` fixture's teardown."""

    def __init__(self, link: SerialLink) -> None:
        self.link = link

    def stop(self) -> None:
        self.link.close()


class HandClock:
    """A clock that only moves when told to."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def statuses(client: ChassisClient, count: int, timeout: float = 5.0) -> list[cp.Frame]:
    got: list[cp.Frame] = []
    wait_for(lambda: got.extend(f for f in client.frames() if f.kind == cp.STATUS) or len(got) >= count, timeout)
    return got


def chassis(fakes: list[Any], spec: dict[str, Any], **kwargs: Any) -> tuple[FakeChassis, HandClock, ChassisClient]:
    clock = HandClock()
    fake = FakeChassis(faults=[spec], clock=clock, **kwargs).start()
    fakes.append(fake)
    link = SerialLink(fake.port, timeout=0.02)
    fakes.append(Closing(link))
    return fake, clock, ChassisClient(link, timeout=0.5)


def enter(fake: Any, clock: HandClock, t: float, kind: str | None) -> None:
    clock.t = t
    wait_for(lambda: (fake.fault_now.kind if fake.fault_now else None) == kind)


def test_freeze_repeats_the_last_status_with_its_old_board_time(fakes: list[Any]) -> None:
    fake, clock, client = chassis(fakes, {"kind": "freeze", "at_s": 10, "for_s": 10})
    before = statuses(client, 3)
    assert len({f.payload for f in before}) == len(before)  # board time moves on
    enter(fake, clock, 12.0, "freeze")
    client.link.flush_input()
    frozen = statuses(client, 5)[1:]  # the first may be the tail of a frame sent before
    assert len({f.payload for f in frozen}) == 1
    last = cp.decode_status(frozen[0])
    enter(fake, clock, 25.0, None)
    client.link.flush_input()
    after = [cp.decode_status(f) for f in statuses(client, 3)[1:]]
    assert all(s.board_ms > last.board_ms for s in after)
    assert fake.fault_counts["freeze"] == 1


def test_silence_answers_nothing_then_the_board_answers_again(fakes: list[Any]) -> None:
    fake, clock, client = chassis(fakes, {"kind": "silence", "at_s": 5, "for_s": 5})
    assert client.request_info().protocol == cp.PROTOCOL_VERSION
    enter(fake, clock, 6.0, "silence")
    client.link.flush_input(0.05)
    with pytest.raises(DeviceTimeout, match="did not answer GET_INFO"):
        client.request_info()
    assert client.frames() == []
    enter(fake, clock, 11.0, None)
    assert client.request_info().ticks_per_m == 4000


def test_garbage_corrupts_bytes_at_the_rate_and_frames_resynchronise_after(fakes: list[Any]) -> None:
    fake, clock, client = chassis(fakes, {"kind": "garbage", "at_s": 1, "for_s": 4, "rate": 0.2})
    statuses(client, 2)
    enter(fake, clock, 2.0, "garbage")
    client.link.flush_input()
    raw = bytearray()
    wait_for(lambda: raw.extend(client.link.read()) or len(raw) > 2500)
    decoder = cp.FrameDecoder()
    good = [f for f in decoder.feed(bytes(raw)) if f.kind == cp.STATUS]
    frames_sent = len(raw) / 26  # a STATUS frame is 26 bytes
    assert decoder.bad_crc > 0 and len(good) < 0.5 * frames_sent  # 1 - 0.8**26: nearly every frame hit
    enter(fake, clock, 6.0, None)
    client.link.flush_input()
    assert len(statuses(client, 4)) >= 4


def test_disconnect_closes_the_port_and_it_comes_back_under_the_link(fakes: list[Any], tmp_path: Path) -> None:
    path = tmp_path / "ttyACM0"
    fake, clock, client = chassis(fakes, {"kind": "disconnect", "at_s": 3, "for_s": 3}, link=path)
    statuses(client, 2)
    old = fake._slave_name
    clock.t = 4.0

    def gone() -> bool:
        try:
            client.frames()
        except DeviceDisconnected:
            return True
        return False

    wait_for(gone)
    wait_for(lambda: not path.is_symlink())  # the I/O thread removes the link after closing the pty
    enter(fake, clock, 7.0, None)
    wait_for(path.is_symlink)
    link = SerialLink(str(path), timeout=0.02)
    fakes.append(Closing(link))
    again = ChassisClient(link, timeout=1.0)
    assert again.request_info().protocol == cp.PROTOCOL_VERSION
    assert fake.fault_counts == {"silence": 0, "garbage": 0, "disconnect": 1, "freeze": 0, "reconnects": 1}
    assert fake._slave_name and old  # a fresh pty (the number may be reused)


def test_the_rplidar_driver_reconnects_through_a_disconnect_fault(tmp_path: Path) -> None:
    clock = HandClock()
    path = tmp_path / "ttyUSB0"
    fake = FakeRplidar(link=path, speedup=5, clock=clock, faults=[{"kind": "disconnect", "at_s": 2, "for_s": 1}])
    fake.start()
    dev = RplidarDevice({"port": str(path), "motor_spinup_s": 0.0, "reset_settle_s": 0.05, "min_points": 10,
                         "response_timeout_s": 0.5, "reconnect_timeout_s": 30.0},
                        context=RuntimeContext(clock=WallClock()), instance_id="lidar")
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 2)
        clock.t = 2.5
        wait_for(lambda: not path.is_symlink())
        clock.t = 3.5
        wait_for(lambda: dev.reconnects == 1, timeout=20.0)
        scans = drain(dev, lambda got: len(got) >= 2, timeout=10.0)
        assert all(isinstance(s, LaserScan) for s in scans)
    finally:
        dev.close()
        fake.stop()


# --------------------------------------------------------------------------- RPLIDAR stream, offline


def lidar_stream(spec: dict[str, Any], times: list[float], seed: int = 0) -> tuple[list[bytes], FakeRplidar]:
    """One revolution of nodes at each time in ``times``."""
    clock = HandClock()
    fake = FakeRplidar(seed=seed, clock=clock, faults=[spec])
    out = []
    for t in times:
        clock.t = t
        out.append(fake.scan_bytes(fake.samples_per_rev))
    return out, fake


def test_a_frozen_lidar_sends_its_last_revolution_again() -> None:
    chunks, fake = lidar_stream({"kind": "freeze", "at_s": 1, "for_s": 1}, [0.0, 0.5, 1.2, 1.5, 2.5])
    assert chunks[2] == chunks[3] == chunks[1]  # the revolution before the freeze, byte for byte
    assert chunks[4] != chunks[1]
    decoder = p.NodeDecoder()
    nodes = decoder.feed(b"".join(chunks[1:4])) + decoder.flush()
    assert len(nodes) == 3 * fake.samples_per_rev and decoder.rejected == 0
    assert len(fake.sent_revolutions()) == 3  # frozen turns were not sent anew


def test_a_silent_lidar_sends_nothing_and_records_nothing() -> None:
    chunks, fake = lidar_stream({"kind": "silence", "at_s": 1, "for_s": 1}, [0.0, 1.0, 1.9, 2.0])
    assert chunks[1] == chunks[2] == b"" and chunks[0] and chunks[3]
    assert sum(len(rev.angles_deg) for rev in fake.sent_revolutions()) == 2 * fake.samples_per_rev


@pytest.mark.parametrize("rate", [0.05, 0.3])
def test_lidar_garbage_is_seeded_and_at_the_rate(rate: float) -> None:
    spec = {"kind": "garbage", "at_s": 0, "for_s": 10, "rate": rate}
    a, _ = lidar_stream(spec, [1.0, 2.0], seed=3)
    b, _ = lidar_stream(spec, [1.0, 2.0], seed=3)
    c, _ = lidar_stream(spec, [1.0, 2.0], seed=4)
    clean, _ = lidar_stream({"kind": "silence", "at_s": 50, "for_s": 1}, [1.0, 2.0], seed=3)
    assert a == b and a != c
    sent = np.frombuffer(b"".join(clean), dtype=np.uint8)
    got = np.frombuffer(b"".join(a), dtype=np.uint8)
    assert got.size == sent.size  # garbage replaces bytes, it does not add any
    assert abs(np.mean(got != sent) - rate) < 4 * np.sqrt(rate * (1 - rate) / sent.size)


def test_stray_bytes_are_inserted_at_the_rate_and_seeded() -> None:
    a = FakeRplidar(seed=1, stray_rate=0.01).scan_bytes(4000)
    b = FakeRplidar(seed=1, stray_rate=0.01).scan_bytes(4000)
    clean = FakeRplidar(seed=1).scan_bytes(4000)
    assert a == b
    extra = (len(a) - len(clean)) / len(clean)
    assert abs(extra - 0.01) < 0.003


# --------------------------------------------------------------------------- MPU6050 bus


def mpu(spec: dict[str, Any]) -> tuple[FakeMpu6050Bus, HandClock]:
    clock = HandClock()
    bus = FakeMpu6050Bus(clock=clock, faults=[spec], seed=5)
    bus.write_byte_data(0x68, r.PWR_MGMT_1, 0x01)  # awake, PLL on the X gyro
    bus.write_byte_data(0x68, r.SMPLRT_DIV, 4)
    return bus, clock


@pytest.mark.parametrize(("kind", "code"), [("silence", errno.EREMOTEIO), ("disconnect", errno.ENXIO)])
def test_mpu6050_silence_and_disconnect_fail_transactions_and_end(kind: str, code: int) -> None:
    bus, clock = mpu({"kind": kind, "at_s": 1, "for_s": 1})
    clock.t = 1.5
    with pytest.raises(OSError) as err:
        bus.read_byte_data(0x68, r.WHO_AM_I)
    assert err.value.errno == code
    clock.t = 2.0
    assert bus.read_byte_data(0x68, r.WHO_AM_I) == r.WHO_AM_I_GENUINE
    assert bus.read_byte_data(0x68, r.PWR_MGMT_1) == 0x01  # the chip kept its set-up


def test_mpu6050_freeze_repeats_the_last_sample() -> None:
    bus, clock = mpu({"kind": "freeze", "at_s": 1, "for_s": 1})
    samples = []
    for t in (0.1, 0.2, 1.1, 1.2, 1.3, 2.1):
        clock.t = t
        samples.append(bytes(bus.read_i2c_block_data(0x68, r.ACCEL_XOUT_H, r.BURST_SIZE)))
    assert samples[0] != samples[1]
    assert samples[2] == samples[3] == samples[4] == samples[1]
    assert samples[5] != samples[1]


def test_mpu6050_garbage_replaces_bytes_read() -> None:
    bus, clock = mpu({"kind": "garbage", "at_s": 1, "for_s": 1, "rate": 0.5})
    clock.t = 1.5
    reads = [bus.read_byte_data(0x68, r.WHO_AM_I) for _ in range(200)]
    wrong = sum(v != r.WHO_AM_I_GENUINE for v in reads)
    assert 60 < wrong < 140


# --------------------------------------------------------------------------- params


def test_fake_plugins_take_faults_in_params_and_name_a_bad_one() -> None:
    ctx = RuntimeContext()
    ok = ChassisFakePty({"faults": [{"kind": "freeze", "at_s": 1, "for_s": 2}]}, context=ctx)
    assert ok.config.faults[0].kind == "freeze"
    with pytest.raises(ConfigError, match=r"faults\.0\.for_s"):
        ChassisFakePty({"faults": [{"kind": "freeze", "at_s": 1}]}, context=ctx)
    with pytest.raises(ConfigError, match=r"faults\.0\.kind"):
        RplidarFakePty({"faults": [{"kind": "melt", "at_s": 1, "for_s": 2}]}, context=ctx)
    with pytest.raises(ConfigError, match="overlap"):
        FakeChassis(faults=[{"kind": "silence", "at_s": 1, "for_s": 2}, {"kind": "freeze", "at_s": 2, "for_s": 2}])


def test_the_chassis_driver_publishes_no_frozen_status_and_then_times_out(fakes: list[Any]) -> None:
    from trenchbot.plugins.sensors.chassis.driver import SerialChassis

    clock = HandClock()
    fake = FakeChassis(faults=[{"kind": "freeze", "at_s": 5, "for_s": 100}], clock=clock).start()
    fakes.append(fake)
    dev = SerialChassis({"port": fake.port, "response_timeout_s": 1.0, "status_timeout_s": 0.5},
                        context=RuntimeContext(clock=WallClock()), instance_id="chassis")
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 3)
        enter(fake, clock, 6.0, "freeze")
        published: list[Any] = []
        with pytest.raises(DeviceTimeout, match=r"repeat board time|no STATUS frame"):
            wait_for(lambda: published.extend(dev.read(float("inf"))) and False, timeout=15.0)
        assert dev.repeated_status > 0
        # without the check, the frozen frame is published again and again (same counts, fresh stamps)
        assert len(published) <= 2  # at most the frames in flight when it froze
    finally:
        dev.close()


def test_the_env_driver_publishes_no_repeated_measurement_and_then_times_out(fakes: list[Any]) -> None:
    pytest.importorskip("minimalmodbus")
    from trenchbot.plugins.sensors.envboard.driver import EnvModbusDevice
    from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard

    clock = HandClock()
    fake = FakeEnvBoard(faults=[{"kind": "freeze", "at_s": 5, "for_s": 100}], clock=clock, update_s=0.05).start()
    fakes.append(fake)
    dev = EnvModbusDevice({"port": fake.port, "poll_hz": 10, "stale_timeout_s": 1.0},
                          context=RuntimeContext(clock=WallClock()), instance_id="env")
    try:
        dev.setup()
        before = drain(dev, lambda got: len(got) >= 21)  # three measurement sets of 7
        assert len({m.header.stamp for m in before}) == len(before) // 7  # one stamp per new set
        enter(fake, clock, 6.0, "freeze")
        with pytest.raises(DeviceTimeout, match="sequence register stuck"):
            wait_for(lambda: dev.read(float("inf")) and False, timeout=15.0)
        assert dev.repeated_readings > 0
    finally:
        dev.close()


def test_the_observed_timer_does_not_count_a_stall_of_the_polling_thread() -> None:
    from trenchbot.plugins.sensors import threaded

    now = [100.0]
    timer = threaded.ObservedTimer(max_step=0.1, clock=lambda: now[0])
    for _ in range(10):  # polling every 20 ms: all of it counts
        now[0] += 0.02
        timer.tick()
    assert timer.elapsed == pytest.approx(0.2)
    now[0] += 5.0  # the thread did not run for 5 s
    assert timer.tick() == pytest.approx(0.3)
    timer.reset()
    assert timer.elapsed == 0.0 and timer.tick() == 0.0
    with pytest.raises(ValueError):
        threaded.ObservedTimer(max_step=0)
