"""Fault injection: the schedule (core.faults) and the simulator's fakes that apply it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.faults import FaultSchedule, FaultSpec, MessageFaults, parse_faults
from trenchbot.core.messages import (
    DepthImage,
    GasReading,
    Header,
    Image,
    ImuSample,
    LaserScan,
    Message,
    Pose2D,
    TrackCommand,
    WheelOdometry,
    stamp_of,
)
from trenchbot.sim.devices import FakeChassis, FakeDepth, FakeEnv, FakeImu, FakeIr, FakeLidar, TrenchSim

# --------------------------------------------------------------------------- the schedule


@pytest.mark.parametrize(("specs", "key"), [
    ([{"kind": "silent", "at_s": 1, "for_s": 1}], "faults.0.kind"),
    ([{"kind": "silence", "at_s": -0.5, "for_s": 1}], "faults.0.at_s"),
    ([{"kind": "freeze", "at_s": 1, "for_s": 0}], "faults.0.for_s"),
    ([{"kind": "garbage", "at_s": 1, "for_s": 1, "rate": 1.5}], "faults.0.rate"),
    ([{"kind": "silence", "at_s": 1, "for_s": 1}, {"kind": "freeze", "at_s": 1, "for_s": 1, "when": 3}],
     "faults.1.when"),
    ([{"kind": "silence", "for_s": 1}], "faults.0.at_s"),
    ([{"kind": "silence", "at_s": "soon", "for_s": 1}], "faults.0.at_s"),
    ([{"kind": "silence", "at_s": math.inf, "for_s": 1}], "faults.0.at_s"),
])
def test_a_bad_fault_spec_is_a_config_error_naming_the_key(specs: list[dict[str, Any]], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_faults(specs)


@pytest.mark.parametrize(("a", "b"), [((1.0, 2.0), (2.5, 1.0)), ((10.0, 0.5), (9.0, 1.01)), ((3.0, 4.0), (4.0, 0.1))])
def test_overlapping_faults_are_refused(a: tuple[float, float], b: tuple[float, float]) -> None:
    specs = [{"kind": "silence", "at_s": a[0], "for_s": a[1]}, {"kind": "freeze", "at_s": b[0], "for_s": b[1]}]
    with pytest.raises(ConfigError, match="overlap"):
        parse_faults(specs)
    touching = [{"kind": "silence", "at_s": 1.0, "for_s": 1.0}, {"kind": "freeze", "at_s": 2.0, "for_s": 1.0}]
    assert len(parse_faults(touching)) == 2


def test_a_fake_with_a_bad_fault_names_its_instance_and_key() -> None:
    with pytest.raises(ConfigError, match=r"lidar: params\.faults\.0\.kind"):
        FakeLidar({"faults": [{"kind": "mute", "at_s": 3, "for_s": 1}]}, instance_id="lidar")


@pytest.mark.parametrize(("at_s", "for_s"), [(0.0, 0.1), (7.3, 2.2), (30.0, 5.0), (0.05, 1e-3)])
def test_active_covers_at_s_up_to_but_not_including_the_end(at_s: float, for_s: float) -> None:
    other = FaultSpec(kind="garbage", at_s=at_s + for_s + 1.0, for_s=1.0)
    schedule = FaultSchedule([other, {"kind": "silence", "at_s": at_s, "for_s": for_s}], seed=1)
    assert [s.at_s for s in schedule.specs] == sorted(s.at_s for s in schedule.specs)
    assert schedule.active(at_s - 1e-6) is None
    assert schedule.kind_at(at_s) == "silence"
    assert schedule.kind_at(at_s + for_s * 0.999) == "silence"
    assert schedule.active(at_s + for_s) is None
    assert schedule.kind_at(other.at_s + 0.5) == "garbage"
    assert schedule.active(other.end_s + 1.0) is None


@pytest.mark.parametrize("rate", [0.05, 0.3, 1.0])
def test_corrupt_bytes_changes_about_rate_of_the_bytes_and_is_seeded(rate: float) -> None:
    data = bytes(range(256)) * 40
    a = FaultSchedule(seed=5).corrupt_bytes(data, rate)
    b = FaultSchedule(seed=5).corrupt_bytes(data, rate)
    c = FaultSchedule(seed=6).corrupt_bytes(data, rate)
    assert a == b and a != c and len(a) == len(data)
    changed = np.frombuffer(a, np.uint8) != np.frombuffer(data, np.uint8)
    assert changed.mean() == pytest.approx(rate, abs=0.02)


def test_corrupt_values_makes_bad_readings_and_keeps_the_shape() -> None:
    values = np.linspace(0.5, 5.0, 4000).reshape(40, 100)
    out = FaultSchedule(seed=2).corrupt_values(values, 0.2)
    assert out.shape == values.shape and out.dtype == values.dtype
    bad = out != values
    assert bad.mean() == pytest.approx(0.2, abs=0.03)
    assert np.isnan(out[bad]).any() and np.isinf(out[bad]).any()
    finite = out[bad & np.isfinite(out)]
    assert finite.size and (np.abs(finite) >= 1e4).all()
    assert np.array_equal(values, np.linspace(0.5, 5.0, 4000).reshape(40, 100))  # the input is untouched
    ints = FaultSchedule(seed=2).corrupt_values(np.zeros(1000, dtype=np.int16), 0.5)
    assert ints.dtype == np.int16 and 0.4 < (ints != 0).mean() < 0.6


def test_corrupt_message_keeps_the_stamp_frame_and_layout() -> None:
    schedule = FaultSchedule(seed=3)
    scan = LaserScan(Header(4.2, "laser"), -math.pi, math.pi, 0.01, 0.0, 0.1, 0.15, 12.0,
                     np.full(629, 2.0, dtype=np.float32))
    bad = schedule.corrupt_message(scan, 0.5)
    assert bad.header == scan.header and bad.angle_increment == scan.angle_increment
    assert bad.ranges.shape == scan.ranges.shape and (~np.isfinite(bad.ranges) | (bad.ranges != 2.0)).any()
    assert (scan.ranges == 2.0).all()
    odom = WheelOdometry(Header(1.0, "odom"), Pose2D(1.0, 2.0, 0.5), 0.2, 0.1, 10, 12)
    bad_odom = schedule.corrupt_message(odom, 1.0)
    assert bad_odom.header == odom.header and (bad_odom.left_ticks, bad_odom.right_ticks) == (10, 12)
    assert bad_odom.linear != 0.2 and bad_odom.pose != odom.pose


def test_message_faults_drop_freeze_corrupt_and_count_reconnects() -> None:
    specs = [{"kind": "silence", "at_s": 1.0, "for_s": 0.5}, {"kind": "freeze", "at_s": 2.0, "for_s": 0.5},
             {"kind": "disconnect", "at_s": 3.0, "for_s": 0.5}, {"kind": "garbage", "at_s": 4.0, "for_s": 0.5,
                                                                   "rate": 1.0}]
    faults = MessageFaults(FaultSchedule(specs, seed=0))
    sent: list[tuple[float, float]] = []  # (due time, stamp sent)
    connected = []
    for k in range(1, 51):
        t = k / 10
        msg = ImuSample(Header(t, "imu"), (0.0, 0.0, 0.1), (0.0, 0.0, 9.8))
        out = faults.apply(t, [msg])
        connected.append((t, faults.connected))
        sent += [(t, m.header.stamp) for m in out]
        if 4.0 <= t < 4.5:
            assert all(not np.isfinite(m.angular_velocity).all() or m.angular_velocity != msg.angular_velocity
                       for m in out)
    due = [t for t, _ in sent]
    assert not any(1.0 <= t < 1.5 for t in due) and not any(3.0 <= t < 3.5 for t in due)
    assert [s for t, s in sent if 2.0 <= t < 2.5] == [pytest.approx(1.9)] * 5  # frozen: old stamp
    assert [c for t, c in connected if 3.0 <= t < 3.5] == [False] * 5 and all(c for t, c in connected if t >= 3.5)
    counts = faults.report()
    assert counts["dropped"] == 10 and counts["frozen"] == 5 and counts["corrupted"] == 5
    assert counts["reconnects"] == 1 and [e["kind"] for e in counts["episodes"]] == [
        "silence", "freeze", "disconnect", "garbage"]


# --------------------------------------------------------------------------- the sim fakes


FAKES = {"lidar": FakeLidar, "depth": FakeDepth, "imu": FakeImu, "chassis": FakeChassis, "env": FakeEnv,
         "ir": FakeIr}
SMALL = {"depth": {"width": 32, "height": 24}, "ir": {"width": 16, "height": 12}}


def make(name: str, faults: list[dict[str, Any]], seed: int = 0) -> tuple[Any, TrenchSim]:
    context = RuntimeContext(seed=seed)
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    sim.setup()
    context.instances["sim"] = sim
    fake = FAKES[name]({**SMALL.get(name, {}), "faults": faults}, context=context, instance_id=name)
    fake.setup()
    context.instances[name] = fake
    return fake, sim


def stream(fake: Any, until: float, step: float = 0.1, drive: bool = False) -> list[tuple[float, Message]]:
    out = []
    k = 0
    while (k + 1) * step <= until + 1e-9:
        k += 1
        t = k * step
        if drive and isinstance(fake, FakeChassis):
            fake.send(TrackCommand(t, 0.2, 0.2))
        out += [(t, m) for m in fake.read(t)]
    return out


@pytest.mark.parametrize("name", sorted(FAKES))
@pytest.mark.parametrize(("at_s", "for_s"), [(1.3, 0.9), (2.05, 1.2)])
def test_silence_sends_nothing_for_the_interval_then_the_same_data_as_without_it(
    name: str, at_s: float, for_s: float
) -> None:
    faulty, _ = make(name, [{"kind": "silence", "at_s": at_s, "for_s": for_s}])
    clean, _ = make(name, [])
    got = stream(faulty, 4.5, drive=True)
    ref = stream(clean, 4.5, drive=True)
    stamps = [stamp_of(m) for _, m in got]
    assert not any(at_s - 1e-9 <= s < at_s + for_s - 1e-9 for s in stamps)
    assert any(s < at_s for s in stamps) and any(s >= at_s + for_s for s in stamps)
    after = [m for _, m in got if stamp_of(m) >= at_s + for_s]
    ref_after = [m for _, m in ref if stamp_of(m) >= at_s + for_s]
    assert len(after) == len(ref_after)
    assert repr(after[-1]) == repr(ref_after[-1])  # the sensor kept measuring: same data as a clean run
    assert faulty.report()["faults"][name]["dropped"] > 0


@pytest.mark.parametrize("name", ["lidar", "imu", "chassis", "depth"])
def test_freeze_repeats_the_last_message_with_its_old_stamp(name: str) -> None:
    faulty, _ = make(name, [{"kind": "freeze", "at_s": 0.73, "for_s": 0.6}])
    got = stream(faulty, 2.0, drive=True)
    last_before = max(stamp_of(m) for _, m in got if stamp_of(m) < 0.73)
    frozen = [m for t, m in got if 0.85 <= t < 1.33]  # reads wholly inside the freeze
    assert frozen and all(stamp_of(m) == last_before for m in frozen)
    assert any(stamp_of(m) >= 1.33 for _, m in got)
    assert faulty.report()["faults"][name]["frozen"] > 0


@pytest.mark.parametrize(("name", "check"), [
    ("lidar", lambda m: not np.isfinite(m.ranges).all() or (m.ranges > 1e3).any()),
    ("depth", lambda m: isinstance(m, DepthImage) and (np.isinf(m.depth).any() or (m.depth > 1e3).any())),
    ("imu", lambda m: not np.isfinite(m.angular_velocity + m.linear_acceleration).all()
     or max(map(abs, m.angular_velocity + m.linear_acceleration)) > 1e3),
    ("env", lambda m: not isinstance(m, GasReading) or not math.isfinite(m.value) or abs(m.value) > 1e3),
    ("ir", lambda m: isinstance(m, Image) and (~np.isfinite(m.data)).any()),
])
def test_garbage_corrupts_values_reproducibly_with_the_seed(name: str, check: Any) -> None:
    spec = [{"kind": "garbage", "at_s": 1.0, "for_s": 1.0, "rate": 0.5}]
    a, _ = make(name, spec, seed=4)
    b, _ = make(name, spec, seed=4)
    got_a = [m for t, m in stream(a, 2.5) if 1.0 <= stamp_of(m) < 2.0]
    got_b = [m for t, m in stream(b, 2.5) if 1.0 <= stamp_of(m) < 2.0]
    assert got_a and any(check(m) for m in got_a)
    assert repr(got_a) == repr(got_b)
    assert a.report()["faults"][name]["corrupted"] == len(got_a)


def test_a_disconnected_chassis_loses_commands_its_watchdog_stops_it_and_it_reconnects() -> None:
    chassis, sim = make("chassis", [{"kind": "disconnect", "at_s": 2.0, "for_s": 1.5}])
    odometry = []
    for k in range(1, 51):
        t = k / 10
        odometry += chassis.read(t)
        chassis.send(TrackCommand(t, 0.2, 0.2))
        assert chassis.connected is not (2.0 <= t < 3.5)
    report = chassis.report()
    assert report["faults"]["chassis"]["lost_commands"] == 15  # 2.0 ... 3.4 s
    assert report["chassis"]["watchdog_stops"] == 1
    assert report["chassis"]["watchdog_stop_times_s"] == [pytest.approx(1.9 + 0.5)]
    assert report["faults"]["chassis"]["reconnects"] == 1
    stamps = [m.header.stamp for m in odometry]
    assert not any(2.0 <= s < 3.5 for s in stamps) and max(stamps) == pytest.approx(5.0)
    assert sim.sim.state_at(3.4).x == pytest.approx(sim.sim.state_at(2.9).x, abs=1e-4)  # at rest, cut off


def test_the_bench_profile_accepts_faults_for_every_fake() -> None:
    from trenchbot.core.profile import load_profile

    for device in ("lidar", "depth", "imu", "chassis", "env", "ir"):
        profile = load_profile("bench", [f"devices.{device}.params.faults=[{{kind: freeze, at_s: 2.5, for_s: 1}}]"])
        (spec,) = profile.devices[device].params["faults"]
        assert (spec["kind"], spec["at_s"], spec["for_s"]) == ("freeze", 2.5, 1)
    with pytest.raises(ConfigError, match=r"devices\.imu.*faults\.0\.for_s"):
        load_profile("bench", ["devices.imu.params.faults=[{kind: freeze, at_s: 2.5, for_s: -1}]"])
