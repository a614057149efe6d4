"""The trackers on synthetic paths with an ideal base: convergence, tracking error, stop at the end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, ControllerError
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Header, Path, Pose2D, VelocityCommand
from trenchbot.plugins.controllers.geometry import PathCursor, densify
from trenchbot.plugins.controllers.pid_tracker import PidTracker
from trenchbot.plugins.controllers.pure_pursuit import PurePursuit


def track(cls: type, points: list[list[float]], start: Pose2D, steps: int = 800, **params: object):
    ctl = cls(params, context=RuntimeContext())
    ctl.setup()
    path = Path(Header(0.0, "map"), np.array(points, dtype=float))
    cursor = PathCursor(densify(path.points, 0.01))
    pose, vel = start, VelocityCommand(0.0, 0.0, 0.0)
    errors, commands = [], []
    for k in range(steps):
        cmd = ctl.compute(ControlInput(k * 0.1, pose, vel, path))
        commands.append(cmd)
        v, w = cmd.linear, cmd.angular
        pose = Pose2D(pose.x + v * 0.1 * math.cos(pose.yaw + w * 0.05),
                      pose.y + v * 0.1 * math.sin(pose.yaw + w * 0.05), pose.yaw + w * 0.1)
        vel = cmd
        errors.append(float(cursor.distance_to(np.array([[pose.x, pose.y]]))[0]))
        if ctl.finished:
            break
    return ctl, pose, np.array(errors), commands


@pytest.mark.parametrize("cls", [PidTracker, PurePursuit])
def test_it_converges_onto_a_straight_path_and_holds_it(cls: type) -> None:
    ctl, pose, errors, commands = track(cls, [[0, 0], [10, 0]], Pose2D(0.0, 0.3, 0.0))
    assert ctl.finished
    assert math.hypot(pose.x - 10, pose.y) < 0.1
    late = errors[len(errors) // 3 : -10]
    assert late.max() < 0.02  # settled on the path
    speeds = [c.linear for c in commands[len(commands) // 3 : -30]]
    assert np.mean(speeds) == pytest.approx(0.2, abs=0.01)  # constant cruise speed


@pytest.mark.parametrize("cls", [PidTracker, PurePursuit])
def test_it_follows_a_bend_within_ten_centimetres(cls: type) -> None:
    ctl, _pose, errors, _ = track(cls, [[0, 0], [4, 0], [4, 3]], Pose2D(0.0, 0.0, 0.0))
    assert ctl.finished
    assert errors.max() < 0.10
    assert errors.mean() < 0.03


def test_the_pid_is_incremental_on_the_track_speed_difference() -> None:
    ctl = PidTracker({"kp": 0.2, "ki": 0.2, "kd": 0.0}, context=RuntimeContext())
    ctl.setup()
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [10.0, 0.0]]))
    pose = Pose2D(1.0, 0.2, 0.0)  # constant error while the pose is held
    us = []
    for k in range(5):
        ctl.compute(ControlInput(k * 0.1, pose, VelocityCommand(0, 0, 0), path))
        us.append(ctl.u)
    e = ctl.errors[0]
    assert us[0] == pytest.approx(0.2 * e)  # starts from the proportional term
    # with a constant error, each cycle adds Ki * dt * e
    assert np.diff(us) == pytest.approx([0.2 * 0.1 * e] * 4)
    left, right = ctl.track_speeds
    assert right - left == pytest.approx(ctl.u)


def test_a_tracker_turns_on_the_spot_when_facing_away() -> None:
    ctl = PurePursuit({}, context=RuntimeContext())
    ctl.setup()
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [5.0, 0.0]]))
    cmd = ctl.compute(ControlInput(0.0, Pose2D(0.0, 0.0, math.pi), VelocityCommand(0, 0, 0), path))
    assert cmd.linear == 0.0 and abs(cmd.angular) > 0.5


@pytest.mark.parametrize("cls", [PidTracker, PurePursuit])
def test_a_reversed_path_is_turned_onto_without_swinging_into_a_trench_wall(cls: type) -> None:
    # the bench's turn-around: facing +x at the end of the outbound leg, the way back runs along -x
    _, pose, errors, _ = track(cls, [[0.0, 0.0], [-5.0, 0.0]], Pose2D(0.0, 0.0, 0.0), steps=150)
    assert errors.max() < 0.1, f"swung {errors.max():.2f} m off the path"
    assert pose.x < -1.0  # and then drove back


def test_a_tracker_needs_a_path_and_valid_parameters() -> None:
    ctl = PidTracker({}, context=RuntimeContext())
    ctl.setup()
    with pytest.raises(ControllerError, match="needs a path"):
        ctl.compute(ControlInput(0.0, Pose2D(), VelocityCommand(0, 0, 0), None))
    with pytest.raises(ControllerError, match="non-finite"):
        ctl.compute(ControlInput(0.0, Pose2D(), VelocityCommand(0, 0, 0),
                                 Path(Header(0, "map"), np.array([[0.0, 0.0], [np.nan, 1.0]]))))
    with pytest.raises(ConfigError, match="min_lookahead"):
        PurePursuit({"min_lookahead": 2.0, "max_lookahead": 1.0}, context=RuntimeContext())


def _speeds_to_the_end(stop_short: float) -> tuple[PidTracker, list[tuple[float, float]]]:
    """(remaining path, commanded speed) each cycle of a pid-tracker on a 3 m line, ideal base."""
    ctl = PidTracker({}, context=RuntimeContext())
    ctl.setup()
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [3.0, 0.0]]))
    ctl.follow(path, stop_short=stop_short)
    pose, vel, out = Pose2D(0.0, 0.0, 0.0), VelocityCommand(0.0, 0.0, 0.0), []
    for k in range(400):
        vel = ctl.compute(ControlInput(k * 0.1, pose, vel, path))
        out.append((3.0 - pose.x, vel.linear))
        if ctl.finished:
            break
        pose = Pose2D(pose.x + vel.linear * 0.1, 0.0, 0.0)
    return ctl, out


def test_stop_short_brakes_for_the_goal_circle_and_still_creeps_on_to_the_end() -> None:
    plain, plain_speeds = _speeds_to_the_end(0.0)
    short, short_speeds = _speeds_to_the_end(0.15)
    assert plain.finished and short.finished  # no standstill short of the end: it creeps on
    at_circle = [v for r, v in short_speeds if 0.15 <= r < 0.17]
    assert at_circle and max(at_circle) < 0.1  # arriving at the goal circle slowly
    assert min(v for r, v in short_speeds[:-1] if r < 0.15) >= 0.03 - 1e-9  # creeping inside it, then the stop
    assert max(v for r, v in plain_speeds if 0.15 <= r < 0.25) == pytest.approx(0.2)  # plain: at cruise speed there
