"""DWA on synthetic inputs: the window, the rollouts, the distance field, avoidance in a corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, ControllerError, NoValidTrajectory
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Header, LaserScan, Path, Pose2D, VelocityCommand
from trenchbot.plugins.controllers.dwa import DistanceField, DwaController, footprint_perimeter, rollout
from trenchbot.plugins.controllers.geometry import to_body
from trenchbot.plugins.controllers.safety import rectangle_distance


def make_dwa(**params: object) -> DwaController:
    dwa = DwaController(params, context=RuntimeContext())
    dwa.setup()
    return dwa


def corridor(x0: float = -3.0, x1: float = 8.0, half: float = 0.6) -> np.ndarray:
    xs = np.arange(x0, x1, 0.05)
    return np.vstack((np.column_stack((xs, np.full_like(xs, half))), np.column_stack((xs, np.full_like(xs, -half)))))


def block(cx: float, y0: float, y1: float, depth: float = 0.2) -> np.ndarray:
    return np.array([[x, y] for x in np.arange(cx - depth / 2, cx + depth / 2 + 1e-9, 0.05)
                     for y in np.arange(y0, y1 + 1e-9, 0.05)])


def drive(dwa: DwaController, obstacles: np.ndarray, path_pts: list[list[float]], steps: int = 300,
          yaw: float = 0.0) -> tuple[Pose2D, float, bool]:
    """Ideal unicycle driven by the DWA; returns the final pose, the minimum true clearance and success."""
    path = Path(Header(0.0, "map"), np.array(path_pts, dtype=float))
    pose, vel = Pose2D(float(path_pts[0][0]), float(path_pts[0][1]), yaw), VelocityCommand(0.0, 0.0, 0.0)
    goal = np.array(path_pts[-1], dtype=float)
    min_clear = math.inf
    for k in range(steps):
        try:
            cmd = dwa.compute(ControlInput(k * 0.1, pose, vel, path, None, obstacles))
        except NoValidTrajectory:
            cmd = VelocityCommand(k * 0.1, 0.0, 0.0)
        v, w = cmd.linear, cmd.angular
        pose = Pose2D(pose.x + v * 0.1 * math.cos(pose.yaw + w * 0.05),
                      pose.y + v * 0.1 * math.sin(pose.yaw + w * 0.05), pose.yaw + w * 0.1)
        vel = cmd
        min_clear = min(min_clear, float(rectangle_distance(to_body(obstacles, pose), 0.25, 0.15).min()))
        if math.hypot(goal[0] - pose.x, goal[1] - pose.y) < 0.12:
            return pose, min_clear, True
    return pose, min_clear, False


def test_the_window_respects_accelerations_and_track_speeds() -> None:
    dwa = make_dwa()
    lim = dwa.limits
    samples = dwa.window(0.1, 0.0)
    assert samples[:, 0].min() >= 0.1 - lim.linear_accel * 0.1 - 1e-12
    assert samples[:, 0].max() <= 0.1 + lim.linear_accel * 0.1 + 1e-12
    assert np.abs(samples[:, 1]).max() <= lim.angular_accel * 0.1 + 1e-12
    assert np.all(np.abs(samples[:, 0]) + np.abs(samples[:, 1]) * lim.track_width / 2 <= lim.max_track_speed + 1e-9)
    assert np.any(samples[:, 1] == 0.0)  # straight ahead is always a candidate
    # from standstill no reversing (min_linear 0) and nothing above the cruise speed
    assert dwa.window(0.0, 0.0)[:, 0].min() == 0.0
    assert dwa.window(0.4, 0.0)[:, 0].max() <= lim.max_linear + 1e-12


def test_rollouts_match_numerical_integration() -> None:
    times = np.arange(1, 21) * 0.1
    v, w = np.array([0.2, 0.15, 0.0]), np.array([0.0, 0.7, -1.0])
    traj = rollout(1.0, -2.0, 0.3, v, w, times)
    for i in range(3):
        x, y, yaw, dt = 1.0, -2.0, 0.3, 1e-4
        for _ in range(round(2.0 / dt)):
            x += v[i] * dt * math.cos(yaw + w[i] * dt / 2)
            y += v[i] * dt * math.sin(yaw + w[i] * dt / 2)
            yaw += w[i] * dt
        assert traj[i, -1, 0] == pytest.approx(x, abs=1e-6)
        assert traj[i, -1, 1] == pytest.approx(y, abs=1e-6)
        assert traj[i, -1, 2] == pytest.approx(yaw, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=1, max_size=30),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_the_distance_field_is_within_a_cell_of_the_true_distance(obstacles, qx, qy) -> None:
    pts = np.array(obstacles)
    field = DistanceField(pts, (0.0, 0.0), 2.0, 0.025, cap=5.0)
    got = field(np.array([qx]), np.array([qy]))[0]
    true = float(np.min(np.hypot(pts[:, 0] - qx, pts[:, 1] - qy)))
    assert abs(got - min(true, 5.0)) <= 0.025 * math.sqrt(2) + 1e-9


def test_the_outline_clearance_equals_the_rectangle_distance() -> None:
    outline = footprint_perimeter(0.5, 0.3, 0.02)
    pts = np.array([[0.6, 0.1], [0.0, -0.5], [-0.4, 0.35]])
    field = DistanceField(pts, (0.0, 0.0), 2.0, 0.01, cap=5.0)
    got = field.along(np.array([[[0.0, 0.0, 0.0]]]), outline)[0, 0]
    true = float(rectangle_distance(pts, 0.25, 0.15).min())
    assert got == pytest.approx(true, abs=0.02)


def test_an_open_corridor_is_driven_straight_at_cruise_speed() -> None:
    dwa = make_dwa()
    pose, clear, ok = drive(dwa, corridor(), [[0.0, 0.0], [3.0, 0.0]])
    assert ok
    assert abs(pose.y) < 0.03
    assert clear > 0.4
    cmd = dwa.compute(ControlInput(0.0, Pose2D(0.0, 0.0, 0.0), VelocityCommand(0, 0.2, 0.0),
                                   Path(Header(0, "map"), np.array([[0, 0], [3, 0]])), None, corridor()))
    assert cmd.linear == pytest.approx(0.2)


@pytest.mark.parametrize("gap_side", [1.0, -1.0])
def test_it_goes_round_an_obstacle_through_the_gap(gap_side: float) -> None:
    # half the corridor blocked at x = 2; the reference path bends into the gap, as the fusion's does
    obstacles = np.vstack((corridor(), block(2.0, *sorted((-gap_side * 0.6, -gap_side * 0.1)))))
    y = gap_side * 0.3
    _pose, clear, ok = drive(make_dwa(), obstacles, [[0, 0], [1.2, 0], [1.7, y], [2.3, y], [2.8, 0], [3.5, 0]])
    assert ok
    assert clear > 0.0


def test_an_obstacle_across_the_corridor_is_never_touched() -> None:
    obstacles = np.vstack((corridor(), block(2.0, -0.6, 0.6)))
    pose, clear, ok = drive(make_dwa(), obstacles, [[0, 0], [3.5, 0]], steps=200)
    assert not ok
    assert clear > 0.0
    assert pose.x < 2.0 - 0.1 - 0.25


def test_no_admissible_trajectory_raises_a_typed_error() -> None:
    dwa = make_dwa()
    # a wall 6 cm ahead of the nose at full speed: every rollout hits it before the base could stop
    obstacles = np.array([[0.31, y] for y in np.linspace(-1.0, 1.0, 41)])
    inputs = ControlInput(0.0, Pose2D(), VelocityCommand(0, 0.2, 0.0), Path(Header(0, "map"), np.array([[0, 0], [2, 0]])),
                          None, obstacles)
    with pytest.raises(NoValidTrajectory, match="no admissible trajectory"):
        dwa.compute(inputs)
    assert dwa.last_result is not None and dwa.last_result.best == -1


def test_the_scan_is_used_when_no_obstacles_are_given() -> None:
    dwa = make_dwa()
    n = 720
    angles = -math.pi + np.arange(n) * 2 * math.pi / n
    ranges = np.full(n, np.nan)
    ranges[np.abs(angles) < 0.3] = 0.5  # a wall 0.5 m ahead
    scan = LaserScan(Header(0.0, "laser"), -math.pi, angles[-1], 2 * math.pi / n, 0.0, 0.1, 0.15, 12.0, ranges)
    inputs = ControlInput(0.0, Pose2D(), VelocityCommand(0, 0.2, 0.0), Path(Header(0, "map"), np.array([[0, 0], [3, 0]])),
                          scan, None)
    assert len(dwa.obstacles_of(inputs)) == int(np.sum(np.abs(angles) < 0.3))
    dwa.compute(inputs)
    result = dwa.last_result
    assert result is not None
    straight = int(np.argmin(np.abs(result.samples[:, 1]) + np.abs(result.samples[:, 0] - 0.2)))
    assert result.clearance[straight] < 0.05  # the wall 0.25 m ahead of the nose is in its way


def test_it_stops_at_the_local_goal_and_needs_a_path() -> None:
    dwa = make_dwa()
    path = Path(Header(0, "map"), np.array([[0, 0], [1, 0]]))
    cmd = dwa.compute(ControlInput(0.0, Pose2D(0.97, 0.0, 0.0), VelocityCommand(0, 0.1, 0.0), path))
    assert (cmd.linear, cmd.angular) == (0.0, 0.0)
    with pytest.raises(ControllerError, match="needs a path"):
        dwa.compute(ControlInput(0.0, Pose2D(), VelocityCommand(0, 0, 0), None))


def test_bad_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="predict_time"):
        DwaController({"predict_time": -1}, context=RuntimeContext())
    with pytest.raises(ConfigError, match="sim_dt"):
        DwaController({"predict_time": 0.5, "sim_dt": 1.0}, context=RuntimeContext())


def test_stopped_just_outside_its_margin_beside_an_obstacle_it_drives_on() -> None:
    # Table 2, 30 m pair 0 (traditional): the robot stopped beside the worker, heading 0.2 deg away
    # from it, 3.9 cm from the obstacle layer's cell centres (1.4 cm from their 2.5 cm discs: inside the
    # 2 cm margin). Its outline points, 6 cm apart, straddled the nearest cell and read 3.1 cm, so it
    # did not count itself inside the margin (escape); every rollout but standing still, straight on
    # included, read 1 cm, under the margin, and none was admissible: it stood there until the
    # mission gave up. These are the worker's cells then, relative to its pose, and the trench walls.
    worker = [[0.005, 0.189], [0.055, 0.189], [0.105, 0.189], [-0.045, 0.239], [0.005, 0.239], [0.055, 0.239],
              [0.105, 0.239], [0.155, 0.239], [-0.045, 0.289], [0.205, 0.289], [-0.095, 0.339], [-0.095, 0.389],
              [-0.045, 0.389], [-0.095, 0.439]]
    walls = [[x, y] for x in np.arange(-0.7, 3.5, 0.05) for y in (-0.611, 0.589)]
    cells = np.array(worker + walls)
    dwa = make_dwa()
    pose, min_clear, arrived = drive(dwa, cells, [[0.0, 0.0], [3.0, 0.0]], steps=200, yaw=math.radians(-0.2))
    assert arrived, f"stuck at x = {pose.x:.3f}"
    start = float(rectangle_distance(to_body(cells, Pose2D(0.0, 0.0, math.radians(-0.2))), 0.25, 0.15).min())
    assert min_clear >= start - 2e-3  # it never got nearer than it started
