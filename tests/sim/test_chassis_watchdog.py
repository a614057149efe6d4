"""The fake chassis's watchdog: the tracks stop when the command stream stops, and never while it flows."""

from __future__ import annotations

import json
import logging

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import TrackCommand, VelocityCommand
from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime
from trenchbot.sim.devices import FakeChassis, FakeLidar, TrenchSim

WATCHDOG = 0.5
SPEED = 0.2


def devices(**chassis_params: object) -> tuple[TrenchSim, FakeChassis, list]:
    """The simulator first (it advances the physics before the chassis reads, as in the profiles), chassis, LIDAR."""
    context = RuntimeContext(seed=3)
    sim = TrenchSim({"world": "straight-10", "slip_noise": 0.0}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    chassis = FakeChassis({"watchdog_s": WATCHDOG, **chassis_params}, context=context, instance_id="chassis")
    lidar = FakeLidar({"beams": 90}, context=context, instance_id="lidar")
    order = [sim, chassis, lidar]
    for device in order:
        device.setup()
    return sim, chassis, order


def read_all(order: list, t: float) -> None:
    for device in order:
        device.read(t)


def decel_time(sim: TrenchSim) -> float:
    return SPEED / sim.sim.motion.track_accel


def test_the_tracks_stop_within_the_watchdog_time_when_commands_stop(caplog: pytest.LogCaptureFixture) -> None:
    sim, chassis, order = devices()
    t = 0.0
    for k in range(1, 21):  # commands at 10 Hz up to t = 2.0 s, then the controller stalls
        t = k / 10
        read_all(order, t)
        chassis.send(TrackCommand(t, SPEED, SPEED))
    last_command = t
    assert chassis.watchdog_stops == 0
    with caplog.at_level(logging.WARNING, logger="trenchbot.sim.devices"):
        # the simulator is stepped in 0.3 s strides that straddle the deadline (2.5 s): the cut is at the deadline
        for t in (2.3, 2.6, 2.9, 3.2, 3.5, 4.5, 5.0):
            read_all(order, t)
    states = sim.sim
    moving = states.state_at(last_command + WATCHDOG - 0.02)
    assert moving.track_left == pytest.approx(SPEED, abs=1e-6) and moving.v > 0.15  # the watchdog did not fire early
    rest_by = last_command + WATCHDOG + decel_time(sim) + 0.02
    at_rest = states.state_at(rest_by)
    assert at_rest.track_left == 0.0 and at_rest.track_right == 0.0 and abs(at_rest.v) < 1e-3
    # stopped then, not at the next 0.3 s step: the distance after the last command is 0.5 s of cruise plus the braking
    travelled = states.state.x - states.state_at(last_command).x
    assert travelled == pytest.approx(SPEED * WATCHDOG + SPEED * decel_time(sim) / 2, abs=0.01)
    assert chassis.watchdog_stops == 1 and chassis.watchdog_times == [pytest.approx(last_command + WATCHDOG)]
    warnings = [r for r in caplog.records if r.name == "trenchbot.sim.devices"]
    assert len(warnings) == 1 and "watchdog stopped the tracks" in warnings[0].getMessage()  # once per stall
    report = chassis.report()["chassis"]
    assert report["watchdog_stops"] == 1 and report["watchdog_s"] == WATCHDOG and report["commands"] == 20
    # the next command re-arms it: a second stall is a second stop
    chassis.send(TrackCommand(5.0, SPEED, SPEED))
    read_all(order, 6.0)
    assert chassis.watchdog_stops == 2 and chassis.watchdog_times[-1] == pytest.approx(5.5)
    for device in reversed(order):
        device.close()
    assert chassis._watchdog not in sim.before_advance


def test_the_watchdog_never_fires_while_commands_keep_coming() -> None:
    sim, chassis, order = devices()
    x0 = sim.sim.state.x
    for k in range(1, 81):  # 8 s at 10 Hz, with a swerve (left, then right) in the middle
        t = k / 10
        read_all(order, t)
        turn = 0.05 if 30 <= k < 35 else -0.05 if 35 <= k < 40 else 0.0
        chassis.send(TrackCommand(t, SPEED - turn, SPEED + turn))
    read_all(order, 8.05)
    assert chassis.watchdog_stops == 0 and chassis.watchdog_times == []
    state = sim.sim.state
    assert state.track_left == pytest.approx(SPEED) and state.v > 0.15
    assert state.x - x0 > 1.4 and sim.sim.stats.collisions == 0  # about 8 s at 0.2 m/s less start-up and slip
    for device in reversed(order):
        device.close()


def test_zero_commands_and_stop_do_not_count_as_a_watchdog_stop() -> None:
    sim, chassis, order = devices()
    chassis.send(TrackCommand(0.0, SPEED, SPEED))
    read_all(order, 0.3)
    chassis.stop()  # an orderly stop disarms it
    read_all(order, 2.0)
    chassis.send(TrackCommand(2.0, 0.0, 0.0))  # so does a zero command: nothing left to stop
    read_all(order, 4.0)
    assert chassis.watchdog_stops == 0 and chassis.stops == 1 and abs(sim.sim.state.v) < 1e-3
    off_sim, off, off_order = devices(watchdog_s=None)
    off.send(TrackCommand(0.0, SPEED, SPEED))
    read_all(off_order, 3.0)
    assert off.watchdog_stops == 0 and off_sim.sim.state.track_left == pytest.approx(SPEED)
    assert off.report()["chassis"]["watchdog_s"] is None
    for device in reversed(order + off_order):
        device.close()


class StallingRuntime(Runtime):
    """The bench devices with a control loop that commands the tracks until ``stall_at`` and then goes quiet."""

    stall_at = 2.0

    def tick(self, t: float) -> None:
        super().tick(t)
        if t <= self.stall_at + 1e-9:
            self.command(VelocityCommand(t, SPEED, 0.0))


@pytest.mark.parametrize("stall_at", [2.0, None], ids=["stalls", "keeps-commanding"])
def test_a_run_whose_control_loop_stalls_reports_the_watchdog_stop(tmp_path, stall_at: float | None) -> None:
    sets = ["devices.sim.params.world=straight-10", "devices.sim.params.slip_noise=0.0", "mission.duration_s=4",
            f"devices.chassis.params.watchdog_s={WATCHDOG}"]
    sets += [f"devices.{d}.enabled=false" for d in ("depth", "imu", "env", "ir")]
    runtime = StallingRuntime(load_profile("bench-devices", sets), output_dir=tmp_path)
    runtime.stall_at = stall_at if stall_at is not None else 1e9
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    chassis = json.loads((tmp_path / "summary.json").read_text())["chassis"]
    sim = runtime.instances["sim"].sim
    if stall_at is None:
        assert chassis["watchdog_stops"] == 0
        assert sim.state_at(3.9).v > 0.15
        return
    assert chassis["watchdog_stops"] == 1 and chassis["watchdog_stop_times_s"] == [pytest.approx(stall_at + WATCHDOG)]
    rest = sim.state_at(stall_at + WATCHDOG + SPEED / sim.motion.track_accel + 0.02)
    assert abs(rest.v) < 1e-3 and rest.track_left == 0.0
    assert sim.state.x - rest.x == pytest.approx(0.0, abs=1e-4)  # and it stays at rest until the end of the run
