"""The obstacle layer (no ghost obstacles), the static mask, the safety guard and the path helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.messages import Header, LaserScan, OccupancyGrid, Pose2D, VelocityCommand
from trenchbot.core.profile import RobotSpec
from trenchbot.plugins.controllers.geometry import PathCursor, densify, inflection_count, turning_points
from trenchbot.plugins.controllers.limits import MotionLimits
from trenchbot.plugins.controllers.navigation import clear_disc
from trenchbot.plugins.controllers.obstacle_layer import ObstacleLayer, StaticMask
from trenchbot.plugins.controllers.safety import SafetyGuard, rectangle_distance

N = 720
ANGLES = -math.pi + np.arange(N) * 2 * math.pi / N


def corridor_scan(t: float, *, box_at: float | None = None, box_half: float = 0.1, no_return: float = np.inf) -> LaserScan:
    s = np.sin(ANGLES)
    with np.errstate(divide="ignore"):
        r = np.minimum(np.where(s > 1e-9, 0.6 / s, np.inf), np.where(s < -1e-9, -0.6 / s, np.inf))
    if box_at is not None:
        hit = np.abs(np.tan(ANGLES) * box_at) <= box_half
        hit &= np.cos(ANGLES) > 0
        r[hit] = np.minimum(r[hit], box_at / np.cos(ANGLES[hit]))
    r[r > 12.0] = no_return
    return LaserScan(Header(t, "laser"), -math.pi, ANGLES[-1], 2 * math.pi / N, 0.0, 0.1, 0.15, 12.0, r)


def box_cells(layer: ObstacleLayer, x: float) -> int:
    pts = layer.occupied_points()
    return int(np.sum((np.abs(pts[:, 0] - x) < 0.08) & (np.abs(pts[:, 1]) < 0.15)))


def test_an_obstacle_appears_at_once_and_is_cleared_when_it_has_gone() -> None:
    layer = ObstacleLayer()
    layer.update(Pose2D(), corridor_scan(0.0, box_at=2.0))
    assert box_cells(layer, 2.0) > 0
    layer.update(Pose2D(), corridor_scan(0.1, box_at=2.0))
    for k in range(3):  # the obstacle has gone: beams now pass through its cells
        layer.update(Pose2D(), corridor_scan(0.2 + 0.1 * k))
    assert box_cells(layer, 2.0) == 0
    walls = layer.occupied_points()
    assert np.sum(np.abs(np.abs(walls[:, 1]) - 0.6) < 0.06) > 100  # the walls stay


def test_invalid_beams_do_not_clear_but_persistence_expires() -> None:
    layer = ObstacleLayer(persistence_s=1.0)
    layer.update(Pose2D(), corridor_scan(0.0, box_at=2.0))
    layer.update(Pose2D(), corridor_scan(0.1, box_at=2.0))
    # the obstacle gone, but the sensor reports nan (no valid return) along the corridor axis
    layer.update(Pose2D(), corridor_scan(0.2, no_return=np.nan))
    assert box_cells(layer, 2.0) > 0
    layer.update(Pose2D(), corridor_scan(1.5, no_return=np.nan))
    assert box_cells(layer, 2.0) == 0


def test_the_window_follows_the_robot_and_keeps_what_it_saw() -> None:
    layer = ObstacleLayer(size_m=6.0)
    layer.update(Pose2D(), corridor_scan(0.0, box_at=2.0))
    layer.update(Pose2D(), corridor_scan(0.1, box_at=2.0))
    before = box_cells(layer, 2.0)
    layer.recentre(1.8, 0.0)  # shifts the window by more than a quarter
    assert layer.origin[0] != math.floor(0.0 / 0.05) - layer.cells // 2
    assert box_cells(layer, 2.0) == before
    grid = layer.to_occupancy_grid()
    assert grid.data.shape == (layer.cells, layer.cells) and (grid.data == 100).sum() == len(layer.occupied_points())


def test_the_static_mask_explains_walls_not_new_obstacles() -> None:
    data = np.zeros((40, 100), dtype=np.int8)
    data[0, :] = 100
    data[-1, :] = 100
    grid = OccupancyGrid(0.05, Pose2D(-1.0, -1.0, 0.0), data)
    mask = StaticMask(grid, margin=0.1)
    pts = np.array([[0.0, -0.97], [0.0, -0.9], [1.0, 0.0], [10.0, 0.0]])
    assert mask.is_static(pts).tolist() == [True, True, False, False]
    assert StaticMask(grid, unknown_static=True).is_static(pts[3:]).tolist() == [True]
    cleared = clear_disc(grid, 0.0, -1.0, 0.2)
    assert cleared.data[0, 20] == 0 and cleared.data[0, 90] == 100


def test_rectangle_distance() -> None:
    pts = np.array([[0.35, 0.0], [0.0, 0.25], [0.35, 0.25], [0.0, 0.0], [0.2, 0.1]])
    d = rectangle_distance(pts, 0.25, 0.15)
    assert d == pytest.approx([0.1, 0.1, math.hypot(0.1, 0.1), -0.15, -0.05])


def guard() -> SafetyGuard:
    robot = RobotSpec()
    return SafetyGuard(length=robot.length, width=robot.width, limits=MotionLimits.from_robot(robot), margin=0.03,
                       degraded_timeout_s=1.0)


def test_the_guard_stops_before_an_obstacle_and_lets_the_robot_back_off() -> None:
    g = guard()
    wall = np.array([[0.35, y] for y in np.linspace(-0.2, 0.2, 9)])
    cmd, reason = g.filter(0.0, Pose2D(), VelocityCommand(0.0, 0.2, 0.0), wall)
    assert reason == "imminent collision" and (cmd.linear, cmd.angular) == (0.0, 0.0)
    far = wall + np.array([2.0, 0.0])
    cmd, reason = g.filter(0.1, Pose2D(), VelocityCommand(0.1, 0.2, 0.0), far)
    assert reason is None and cmd.linear == 0.2
    # already close on the left: driving on parallel to it is not a collision course
    side = np.array([[x, 0.17] for x in np.linspace(-0.2, 0.2, 9)])
    assert not g.imminent_collision(Pose2D(), VelocityCommand(0.0, 0.2, 0.0), side)
    assert g.imminent_collision(Pose2D(), VelocityCommand(0.0, 0.2, 1.0), side)
    assert g.collision_stops == 1


def test_the_guard_stops_when_the_pose_is_lost_too_long() -> None:
    g = guard()
    go = VelocityCommand(0.0, 0.2, 0.0)
    assert g.filter(0.0, Pose2D(), go, np.zeros((0, 2)), degraded=True)[1] is None
    assert g.filter(0.5, Pose2D(), go, np.zeros((0, 2)), degraded=True)[1] is None
    assert g.filter(1.2, Pose2D(), go, np.zeros((0, 2)), degraded=True)[1] == "pose lost"
    assert g.filter(1.3, Pose2D(), go, np.zeros((0, 2)), degraded=False)[1] is None
    assert g.pose_lost_stops == 1


def test_path_helpers() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0]])
    assert turning_points(pts).tolist() == [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]
    assert inflection_count(pts) == 1
    dense = densify(pts, 0.3)
    assert np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1)) <= 0.3 + 1e-12
    assert any(np.allclose(p, [2.0, 0.0]) for p in dense)  # the corner survives
    cursor = PathCursor(dense)
    proj = cursor.project(1.0, 0.2)
    assert proj.s == pytest.approx(1.0) and proj.cross_track == pytest.approx(0.2)
    assert cursor.project(1.0, -0.2).cross_track == pytest.approx(-0.2)
    assert cursor.length == pytest.approx(4.0)


def test_the_cursor_does_not_jump_back_along_a_u_turn() -> None:
    u = densify(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.6], [0.0, 0.6]]), 0.05)
    cursor = PathCursor(u, search_back_m=0.3, search_ahead_m=1.0)
    for x in np.linspace(0.0, 3.0, 31):
        cursor.project(x, 0.05)
    for x in np.linspace(3.0, 1.0, 21):
        proj = cursor.project(x, 0.55)
    assert proj.s > 3.6  # on the return leg, not back on the first one
