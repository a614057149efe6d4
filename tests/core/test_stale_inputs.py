"""The stale-input guard: the robot waits for sensors while a required control input is old or missing.

Unit tests of :class:`trenchbot.core.safety.InputGuard`, the runtime's guard with scripted devices (a LIDAR
that falls silent or freezes, a chassis that drives a ground-truth robot at the commanded speed), and
closed-loop runs of ``bench-nav`` on the 10 m trench with faults on the fake LIDAR, IMU, depth camera and
chassis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pytest
from pydantic import Field
from trenchbot.core.errors import ConfigError
from trenchbot.core.kinds import Actuator, ControlInput, Device, FusionPolicy, Observer, Slam
from trenchbot.core.messages import (
    GROUND_TRUTH_FRAME,
    Header,
    ImuSample,
    LaserScan,
    Message,
    OccupancyGrid,
    Pose2D,
    PoseStamped,
    SensorWait,
    TrackCommand,
    VelocityCommand,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.core.profile import load_profile, validate_profile
from trenchbot.core.registry import PluginRegistry
from trenchbot.core.runtime import Runtime
from trenchbot.core.safety import InputGuard, SafetySpec

# --------------------------------------------------------------------------- InputGuard


def feed(guard: InputGuard, name: str, rate: float, t0: float, t1: float, source: str = "dev") -> None:
    n0, n1 = math.ceil(t0 * rate - 1e-9), math.floor(t1 * rate + 1e-9)
    for n in range(n0, n1 + 1):
        guard.seen(name, source, n / rate)


@pytest.mark.parametrize(("rate", "max_age"), [(10.0, 0.25), (5.0, 0.5), (50.0, 0.15), (200.0, 0.15)])
def test_the_default_max_age_is_two_and_a_half_periods_at_least_one_and_a_half_control_periods(
    rate: float, max_age: float
) -> None:
    guard = InputGuard(control_rate_hz=10.0)
    assert guard.max_age("scan") == 1.0  # no period known yet: first_age_s
    feed(guard, "scan", rate, 0.0, 2.0)
    assert guard.max_age("scan") == pytest.approx(max_age)


@pytest.mark.parametrize(("rate", "last", "stale_at"), [(10.0, 7.2, 7.5), (10.0, 3.1, 3.4), (5.0, 4.0, 4.6)])
def test_a_silent_input_is_stale_once_past_its_max_age_and_fresh_at_its_next_message(
    rate: float, last: float, stale_at: float
) -> None:
    guard = InputGuard(control_rate_hz=10.0)
    feed(guard, "scan", rate, 0.0, last)
    t = last
    while not guard.check(round(t, 6)):
        t += 0.1
        assert t < last + 2.0
    assert t == pytest.approx(stale_at)
    assert guard.stops[-1].inputs == ["scan (dev)"] and guard.stops[-1].stale_from == pytest.approx(last)
    assert guard.check(t + 1.0)  # still no message: still waiting
    guard.seen("scan", "dev", t + 1.05)
    assert not guard.check(t + 1.1)
    report = guard.report(t + 2.0)
    assert report["stale_input_stops"] == 1
    assert report["waiting_for_sensors_s"] == pytest.approx(1.1 + (t - stale_at), abs=1e-6)
    assert report["inputs"]["scan"]["episodes"][0]["fresh_s"] == pytest.approx(t + 1.1)


def test_a_frozen_input_repeating_its_old_stamp_is_stale() -> None:
    guard = InputGuard(control_rate_hz=10.0)
    feed(guard, "imu", 200.0, 0.0, 5.0)
    for k in range(1, 10):  # the same message again and again, old stamp
        guard.seen("imu", "dev", 5.0)
        stale = guard.check(5.0 + 0.1 * k)
        assert stale is (0.1 * k > 0.15 + 1e-9)
    assert guard.inputs["imu"].messages == 1001


def test_an_input_that_is_not_required_is_recorded_but_does_not_stop_the_robot() -> None:
    guard = InputGuard(control_rate_hz=10.0)
    guard.fuses_depth = True
    feed(guard, "scan", 10.0, 0.0, 9.0)
    feed(guard, "depth", 10.0, 0.0, 3.0)
    for k in range(31, 91):
        feed(guard, "scan", 10.0, k / 10, k / 10)
        assert not guard.check(k / 10)
    report = guard.report(9.0)
    assert report["stale_input_stops"] == 0
    assert report["inputs"]["depth"]["stale_episodes"] == 1 and not report["inputs"]["depth"]["required"]
    assert "LIDAR alone" in report["notes"][0]


def test_max_age_overrides_and_a_disabled_guard() -> None:
    guard = InputGuard(SafetySpec(max_age_s={"scan": 0.55}), control_rate_hz=10.0)
    feed(guard, "scan", 10.0, 0.0, 2.0)
    assert guard.max_age("scan") == 0.55
    assert not guard.check(2.5) and guard.check(2.6)
    off = InputGuard(SafetySpec(enabled=False), control_rate_hz=10.0)
    feed(off, "scan", 10.0, 0.0, 2.0)
    assert not off.check(9.0) and off.report(9.0)["stale_input_stops"] == 0
    assert off.report(9.0)["inputs"]["scan"]["stale_episodes"] == 1


def test_bad_safety_settings_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"mission\.safety\.required\.0"):
        load_profile("bench-nav", ["mission.safety.required=[lidar]"], validate_plugins=False)
    with pytest.raises(ConfigError, match=r"mission\.safety\.stale_periods"):
        load_profile("bench-nav", ["mission.safety.stale_periods=0.5"], validate_plugins=False)


def test_travel_on_stale_data_is_measured_on_ground_truth_from_the_last_fresh_stamp() -> None:
    guard = InputGuard(control_rate_hz=10.0)
    x = 0.0
    for k in range(1, 401):  # 50 Hz ground truth, 0.2 m/s until the stop at 7.5 s, then at rest
        t = k / 50
        if t <= 7.5 + 1e-9:
            x += 0.2 / 50
        guard.ground_truth(t, x, 0.0)
        if k % 5 == 0:
            if t <= 7.2 + 1e-9:
                guard.seen("scan", "dev", t)
            guard.check(t)
    stop = guard.stops[0]
    assert stop.detected == pytest.approx(7.5)
    assert stop.travel == pytest.approx(0.2 * 0.3, abs=1e-6)
    assert stop.at_rest == pytest.approx(7.52)


@pytest.mark.parametrize(("gyro", "accel", "why"), [
    ((0.1, math.nan, 0.0), (0.0, 0.0, 9.8), "non-finite"),
    ((0.0, 0.0, 0.0), (math.inf, 0.0, 9.8), "non-finite"),
    ((0.0, 0.0, -40.0), (0.0, 0.0, 9.8), "full scale"),
    ((0.0, 0.0, 0.0), (0.0, -170.0, 9.8), "full scale"),
    ((0.0, 0.0, 30.0), (100.0, 0.0, 9.8), None),
])
def test_implausible_imu_samples(gyro: tuple[float, float, float], accel: tuple[float, float, float],
                                 why: str | None) -> None:
    from trenchbot.core.profile import RobotSpec

    problem = InputGuard().implausible("imu", ImuSample(Header(1.0, "imu"), gyro, accel), RobotSpec())
    assert (problem is None) if why is None else (why in str(problem))


def test_implausible_odometry_jumps_and_speeds() -> None:
    from trenchbot.core.messages import WheelOdometry
    from trenchbot.core.profile import RobotSpec

    guard, robot = InputGuard(), RobotSpec()

    def odom(t: float, x: float, v: float = 0.2, yaw: float = 0.0) -> WheelOdometry:
        return WheelOdometry(Header(t, "odom"), Pose2D(x, 0.0, yaw), v, 0.0)

    assert guard.implausible("chassis", odom(1.0, 0.2), robot) is None
    assert guard.implausible("chassis", odom(1.02, 0.204), robot) is None
    assert "jumps" in str(guard.implausible("chassis", odom(1.04, 3.7e5), robot))
    assert "speed" in str(guard.implausible("chassis", odom(1.04, 0.208, v=-2e6), robot))
    assert "non-finite" in str(guard.implausible("chassis", odom(1.04, 0.208, yaw=math.nan), robot))
    assert guard.implausible("chassis", odom(1.04, 0.208), robot) is None  # against the last accepted one
    assert guard.implausible("chassis", odom(6.04, 1.2), robot) is None  # 5 s later, 1 m on: possible
    assert guard.implausible("other", odom(6.06, 50.0), robot) is None  # another source has its own history


# --------------------------------------------------------------------------- the runtime with scripted devices


class ScriptedLidar(Device):
    """10 Hz scans; silent or frozen (the last scan again, old stamp) between ``off`` times."""

    name: ClassVar[str] = "scripted-lidar"

    class Config(PluginConfig):
        rate_hz: float = 10.0
        off: tuple[float, float] = (math.inf, math.inf)
        mode: str = "silence"

    config: Config

    def on_configure(self) -> None:
        self.n = 0
        self.last: LaserScan | None = None

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        while (self.n + 1) / self.config.rate_hz <= until + 1e-9:
            self.n += 1
            t = self.n / self.config.rate_hz
            if self.config.off[0] <= t < self.config.off[1]:
                if self.config.mode == "freeze" and self.last is not None:
                    out.append(self.last)
                continue
            scan = LaserScan(Header(t, "laser"), -math.pi, math.pi, 2 * math.pi / 8, 0.0, 0.1, 0.1, 10.0,
                             np.full(8, 2.0, dtype=np.float32))
            self.last = scan
            out.append(scan)
        return out


class TruthChassis(Actuator):
    """Moves a point robot at the commanded speed (instantly), publishes it as 50 Hz ground truth and 200 Hz IMU."""

    name: ClassVar[str] = "truth-chassis"

    class Config(PluginConfig):
        imu_off: tuple[float, float] = (math.inf, math.inf)

    config: Config

    def on_configure(self) -> None:
        self.x, self.t, self.v = 0.0, 0.0, 0.0
        self.n_gt = 0
        self.n_imu = 0
        self.commands: list[tuple[float, float]] = []

    def send(self, command: TrackCommand) -> None:
        self.v = (command.left + command.right) / 2
        self.commands.append((self.t, self.v))

    def stop(self) -> None:
        self.v = 0.0

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        while (self.n_gt + 1) / 50 <= until + 1e-9:
            self.n_gt += 1
            t = self.n_gt / 50
            self.x += self.v * (t - self.t)
            self.t = t
            out.append(PoseStamped(Header(t, GROUND_TRUTH_FRAME), Pose2D(self.x, 0.0, 0.0)))
        while (self.n_imu + 1) / 200 <= until + 1e-9:
            self.n_imu += 1
            t = self.n_imu / 200
            if not self.config.imu_off[0] <= t < self.config.imu_off[1]:
                out.append(ImuSample(Header(t, "imu"), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
        return out


class ScanSlam(Slam):
    """A pose per scan, stamped with it."""

    name: ClassVar[str] = "scan-slam"

    def on_configure(self) -> None:
        self.scans: list[float] = []

    def add_scan(self, scan: Any) -> PoseStamped:
        self.scans.append(scan.header.stamp)
        return PoseStamped(Header(scan.header.stamp, "map"), Pose2D())

    def pose(self) -> PoseStamped | None:
        return None

    def map(self) -> OccupancyGrid:
        return OccupancyGrid(0.1, Pose2D(), np.zeros((1, 1), dtype=np.int8))

    def trajectory(self) -> list[PoseStamped]:
        return []


class Forward(FusionPolicy):
    """0.2 m/s ahead, always; records the cycles it was stepped and the stamps it saw."""

    name: ClassVar[str] = "forward"

    class Config(PluginConfig):
        speed: float = Field(0.2)

    config: Config

    def on_configure(self) -> None:
        self.steps: list[ControlInput] = []

    def step(self, inputs: ControlInput) -> VelocityCommand:
        self.steps.append(inputs)
        return VelocityCommand(inputs.stamp, self.config.speed, 0.0)


class WaitLog(Observer):
    name: ClassVar[str] = "wait-log"

    def on_configure(self) -> None:
        self.events: list[SensorWait] = []

    def on_message(self, source: str, message: Message) -> None:
        if isinstance(message, SensorWait):
            self.events.append(message)


_REG: PluginRegistry | None = None


def reg() -> PluginRegistry:
    global _REG
    if _REG is None:
        _REG = PluginRegistry()
        _REG.register_classes(ScriptedLidar, TruthChassis, ScanSlam, Forward, WaitLog, name="test-stale",
                              distribution="test")
    return _REG


def scripted_run(lidar: dict[str, Any], chassis: dict[str, Any] | None = None, duration: float = 10.0,
                 safety: dict[str, Any] | None = None) -> tuple[Runtime, dict[str, Any]]:
    profile = {
        "name": "stale", "clock": "simulated",
        "devices": {"chassis": {"type": "truth-chassis", "params": chassis or {}},
                    "lidar": {"type": "scripted-lidar", "params": lidar}},
        "chassis": "chassis",
        "slam": {"type": "scan-slam"},
        "fusion": {"type": "forward"},
        "observers": {"waits": {"type": "wait-log"}},
        "mission": {"duration_s": duration, "safety": safety or {}},
    }
    runtime = Runtime(validate_profile(profile, registry=reg()), registry=reg())
    summary = runtime.run().as_dict()
    assert summary["status"] == "completed", summary["error"]
    return runtime, summary


def speed_at(chassis: TruthChassis, t: float) -> float:
    """The commanded speed in force at ``t``."""
    v = 0.0
    for when, speed in chassis.commands:
        if when <= t + 1e-9:
            v = speed
    return v


@pytest.mark.parametrize(("mode", "off"), [("silence", (7.3, 9.5)), ("freeze", (7.3, 9.5)),
                                            ("silence", (3.05, 3.9)), ("freeze", (5.5, 8.2))])
def test_the_runtime_stops_on_a_silent_or_frozen_lidar_and_resumes(mode: str, off: tuple[float, float]) -> None:
    runtime, summary = scripted_run({"off": list(off), "mode": mode})
    chassis = runtime.instances["chassis"]
    assert isinstance(chassis, TruthChassis)
    last_fresh = math.ceil(off[0] * 10 - 1e-9) / 10 - 0.1
    stop_at = round(last_fresh + 0.3, 6)  # the third scan in a row missing
    resume_at = math.ceil(off[1] * 10 - 1e-9) / 10
    assert speed_at(chassis, stop_at - 0.1) == pytest.approx(0.2)
    assert speed_at(chassis, stop_at) == 0.0 and speed_at(chassis, resume_at - 0.1) == 0.0
    assert speed_at(chassis, resume_at) == pytest.approx(0.2)
    fusion = runtime.fusion
    assert isinstance(fusion, Forward)
    stepped = {round(s.stamp, 6) for s in fusion.steps}
    assert not any(stop_at <= t < resume_at for t in stepped)  # the policy is not stepped while waiting
    assert round(stop_at - 0.1, 6) in stepped
    safety = summary["safety"]
    assert safety["stale_input_stops"] == 1
    assert safety["waiting_for_sensors_s"] == pytest.approx(resume_at - stop_at)
    stop = safety["stops"][0]
    assert stop["stopped_s"] == pytest.approx(stop_at) and stop["resumed_s"] == pytest.approx(resume_at)
    assert "scan (lidar)" in stop["inputs"] and "pose (slam)" in stop["inputs"]
    assert stop["travel_on_stale_m"] == pytest.approx(0.2 * 0.3, abs=1e-6)  # last fresh scan -> the stop
    assert safety["max_travel_on_stale_m"] == pytest.approx(0.06, abs=1e-6)
    if mode == "freeze":
        assert safety["repeated_stamps_dropped"] > 0
        slam = runtime.slam
        assert isinstance(slam, ScanSlam) and slam.scans == sorted(set(slam.scans))  # SLAM never got a repeat
    waits = runtime.instances["waits"]
    assert isinstance(waits, WaitLog)
    assert [(round(e.header.stamp, 6), e.waiting) for e in waits.events] == [(stop_at, True), (resume_at, False)]
    assert "scan (lidar)" in waits.events[0].inputs


def test_the_control_input_carries_the_stamps_of_the_inputs() -> None:
    runtime, _ = scripted_run({}, duration=2.0)
    fusion = runtime.fusion
    assert isinstance(fusion, Forward)
    last = fusion.steps[-1]
    assert set(last.stamps) >= {"scan", "pose", "imu"}
    assert last.stamps["scan"] == pytest.approx(last.stamp) and last.stamps["imu"] == pytest.approx(last.stamp)


def test_the_runtime_stops_on_a_silent_imu() -> None:
    _, summary = scripted_run({}, chassis={"imu_off": [4.42, 6.0]})
    stop = summary["safety"]["stops"][0]
    assert stop["inputs"] == ["imu (chassis)"]
    assert stop["stopped_s"] == pytest.approx(4.6)  # last sample 4.415 s, 0.185 s old at 4.6 > 0.15
    assert stop["resumed_s"] == pytest.approx(6.0)


def test_a_disabled_guard_lets_the_robot_drive_on_a_dead_scan() -> None:
    runtime, summary = scripted_run({"off": [3.0, 20.0]}, safety={"enabled": False})
    chassis = runtime.instances["chassis"]
    assert isinstance(chassis, TruthChassis)
    assert speed_at(chassis, 9.0) == pytest.approx(0.2)
    assert summary["safety"]["stale_input_stops"] == 0


# --------------------------------------------------------------------------- closed loop: bench-nav, 10 m


def bench_nav(faults: dict[str, list[dict[str, Any]]], *, seed: int = 0, goal: float = 6.0) -> dict[str, Any]:
    overrides = ["devices.sim.params.world=straight-10", f"fusion.params.goal=[{goal}, 0.0]",
                 "mission.duration_s=60", f"seed={seed}"]
    for device, specs in faults.items():
        items = ", ".join("{" + ", ".join(f"{k}: {v}" for k, v in spec.items()) + "}" for spec in specs)
        overrides.append(f"devices.{device}.params.faults=[{items}]")
    summary = Runtime(load_profile("bench-nav", overrides)).run().as_dict()
    assert summary["status"] == "completed", summary["error"]
    return summary


def assert_stopped_and_resumed(summary: dict[str, Any], at_s: float, for_s: float, inputs: set[str]) -> None:
    assert summary["success"] is True and summary["collisions"] == 0
    safety = summary["safety"]
    assert safety["stale_input_stops"] == 1, safety["stops"]
    stop = safety["stops"][0]
    assert {name.split(" ")[0] for name in stop["inputs"]} == inputs
    # zero speed commanded within 0.35 s of the fault (the third message in a row missing, to the control
    # period), the robot at rest 0.2-0.25 s later (the tracks' deceleration)
    assert 0.0 < stop["stopped_s"] - at_s <= 0.35
    assert stop["at_rest_s"] is not None and stop["at_rest_s"] - stop["stopped_s"] <= 0.3
    assert stop["travel_on_stale_m"] < 0.10
    assert safety["max_travel_on_stale_m"] < 0.10
    assert at_s + for_s <= stop["resumed_s"] <= at_s + for_s + 0.3
    assert safety["waiting_for_sensors_s"] == pytest.approx(stop["resumed_s"] - stop["stopped_s"])


@pytest.mark.slow
@pytest.mark.parametrize(("device", "fault", "seed", "inputs"), [
    ("lidar", {"kind": "silence", "at_s": 7.3, "for_s": 2.2}, 0, {"scan", "fused_scan", "pose"}),
    ("lidar", {"kind": "freeze", "at_s": 11.65, "for_s": 1.4}, 2, {"scan", "fused_scan", "pose"}),
    ("imu", {"kind": "silence", "at_s": 9.13, "for_s": 2.2}, 1, {"imu"}),
    ("chassis", {"kind": "silence", "at_s": 6.1, "for_s": 3.05}, 3, {"odometry"}),
    # every sample implausible (NaN, inf, beyond full scale): as good as silent
    ("imu", {"kind": "garbage", "at_s": 8.22, "for_s": 1.6, "rate": 1.0}, 5, {"imu"}),
])
def test_bench_nav_stops_on_a_dead_input_and_reaches_the_goal(
    device: str, fault: dict[str, Any], seed: int, inputs: set[str]
) -> None:
    summary = bench_nav({device: [fault]}, seed=seed)
    assert_stopped_and_resumed(summary, fault["at_s"], fault["for_s"], inputs)
    (episode,) = summary["faults"][device]["episodes"]
    assert episode == {"kind": fault["kind"], "at_s": fault["at_s"], "for_s": fault["for_s"]}


@pytest.mark.slow
def test_bench_nav_drops_implausible_imu_samples_and_goes_on() -> None:
    summary = bench_nav({"imu": [{"kind": "garbage", "at_s": 5.4, "for_s": 3.3, "rate": 0.2}]}, seed=6)
    assert summary["success"] is True and summary["collisions"] == 0
    safety = summary["safety"]
    assert safety["stale_input_stops"] == 0
    assert safety["invalid_dropped"] > 300  # of 660 samples, each with six values corrupted at 20 %


@pytest.mark.slow
def test_bench_nav_goes_on_with_the_lidar_alone_when_the_depth_camera_is_silent() -> None:
    summary = bench_nav({"depth": [{"kind": "silence", "at_s": 8.4, "for_s": 2.7}]}, seed=4)
    assert summary["success"] is True and summary["collisions"] == 0
    safety = summary["safety"]
    assert safety["stale_input_stops"] == 0 and safety["waiting_for_sensors_s"] == 0.0
    depth = safety["inputs"]["depth"]
    assert depth["required"] is False and depth["stale_episodes"] == 1
    episode = depth["episodes"][0]
    assert 8.4 < episode["detected_s"] <= 8.9 and 11.1 <= episode["fresh_s"] <= 11.3
    assert any("LIDAR alone" in note for note in safety["notes"])
    assert summary["scan_fusion"]["stale_pseudo"] >= 20  # 2.7 s of 10 Hz scans fused without depth


# --------------------------------------------------------------------------- SLAM: no scans -> degraded


@pytest.mark.parametrize(("slam_type", "k", "gap_from"), [("adaptive", 5, 2.0), ("fixed-keyframe", 3, 1.4)])
def test_a_slam_that_receives_no_scans_for_k_periods_reports_degraded(slam_type: str, k: int, gap_from: float) -> None:
    from trenchbot.core.context import RuntimeContext
    from trenchbot.core.messages import WheelOdometry
    from trenchbot.core.registry import default_registry

    from tests.slam.synthetic import corridor_segments, drive

    context = RuntimeContext()
    cls = default_registry().get("slam", slam_type)
    slam = cls({"silent_scans_k": k}, context=context, instance_id="slam")
    slam.setup()
    poses = [Pose2D(1.0 + 0.02 * n, 0.0, 0.0) for n in range(60)]
    silent_until = gap_from + 1.5
    for message in drive(poses, corridor_segments(20.0)):
        stamp = message.header.stamp
        if isinstance(message, LaserScan):
            if gap_from <= stamp < silent_until:
                continue  # the LIDAR is silent
            slam.add_scan(message)
        elif isinstance(message, WheelOdometry):
            slam.add_odometry(message)
        else:
            slam.add_imu(message)
        if isinstance(message, WheelOdometry):  # before the scan of the same stamp
            last_scan = gap_from - 0.1 if gap_from <= stamp <= silent_until else stamp - 0.1
            if abs(stamp - last_scan - k * 0.1) > 0.05:
                assert slam.degraded() is (stamp - last_scan > k * 0.1), stamp
    assert not slam.degraded()
    assert slam.metrics()["silent_spells"] == 1
    context.clock.sleep_until(5.9 + 0.1 * k + 0.05)  # the run clock alone: the last scan was at 5.9 s
    assert slam.degraded()
    assert slam.metrics()["silent_spells"] == 2
    slam.close()


@pytest.mark.slow
def test_the_inspection_record_holds_the_waits(tmp_path: Any) -> None:
    from trenchbot.plugins.inspection.record import read_record

    overrides = ["mission.duration_s=8", "devices.lidar.params.faults=[{kind: silence, at_s: 4.35, for_s: 1.2}]"]
    summary = Runtime(load_profile("bench", overrides), output_dir=tmp_path).run().as_dict()
    assert summary["status"] == "completed", summary["error"]
    safety = summary["safety"]
    assert safety["stale_input_stops"] == 1  # the inspection mission obeys the same guard
    assert safety["stops"][0]["stopped_s"] == pytest.approx(4.6) and safety["max_travel_on_stale_m"] < 0.10
    record = read_record(tmp_path)
    assert [(line["t"], line["waiting"]) for line in record.sensors] == [(pytest.approx(4.6), True),
                                                                          (pytest.approx(5.6), False)]
    assert "scan (lidar)" in record.sensors[0]["inputs"] and "waiting for sensors" in record.sensors[0]["reason"]
