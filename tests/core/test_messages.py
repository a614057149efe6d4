"""Typed messages: geometry conventions (REP-103), scans, grids, commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from trenchbot.core.messages import (
    Attitude,
    CameraIntrinsics,
    DepthImage,
    Header,
    LaserScan,
    OccupancyGrid,
    Path,
    Pose2D,
    TrackCommand,
    VelocityCommand,
    wrap_angle,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
coords = st.floats(-100, 100, allow_nan=False)


@given(coords, coords, angles, coords, coords, angles)
def test_pose_between_inverts_compose(x1, y1, a1, x2, y2, a2):
    p, q = Pose2D(x1, y1, a1), Pose2D(x2, y2, a2)
    back = p.compose(p.between(q))
    assert back.x == pytest.approx(q.x, abs=1e-9)
    assert back.y == pytest.approx(q.y, abs=1e-9)
    assert math.cos(back.yaw - q.yaw) == pytest.approx(1.0)


def test_pose_compose_is_counter_clockwise():
    p = Pose2D(1.0, 0.0, math.pi / 2)
    q = p.compose(Pose2D(1.0, 0.0, 0.0))  # one metre ahead of a robot facing +y
    assert (q.x, q.y) == pytest.approx((1.0, 1.0))
    assert np.allclose(p.as_matrix() @ [1, 0, 1], [1, 1, 1])


def test_wrap_angle_range():
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-0.5) == pytest.approx(-0.5)


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), angles)
def test_attitude_quaternion_round_trip(roll, pitch, yaw):
    att = Attitude(roll, pitch, yaw)
    back = Attitude.from_quaternion(*att.as_quaternion())
    assert np.allclose(back.as_matrix(), att.as_matrix(), atol=1e-9)


def test_positive_pitch_tilts_the_nose_down():
    forward = Attitude(0.0, math.radians(10), 0.0).as_matrix() @ [1.0, 0.0, 0.0]
    assert forward[2] < 0


def test_track_command_round_trip():
    cmd = VelocityCommand(0.0, 0.2, 0.4)
    tracks = TrackCommand.from_velocity(cmd, 0.25)
    assert tracks.right > tracks.left  # turning left (CCW) speeds up the right track
    back = tracks.to_velocity(0.25)
    assert (back.linear, back.angular) == pytest.approx((0.2, 0.4))


def test_laser_scan_points_and_validity():
    ranges = np.array([1.0, np.nan, 0.05, 2.0, 50.0], dtype=np.float32)
    scan = LaserScan(Header(0.0, "laser"), -math.pi / 2, math.pi / 2, math.pi / 4, 0, 0.1, 0.1, 10.0, ranges)
    assert scan.valid_mask.tolist() == [True, False, False, True, False]
    pts = scan.points()
    assert np.allclose(pts, [[0.0, -1.0], [math.sqrt(2), math.sqrt(2)]], atol=1e-6)


def test_occupancy_grid_cells_follow_nav_msgs():
    grid = OccupancyGrid(0.5, Pose2D(-1.0, -2.0), np.zeros((4, 6), dtype=np.int8))
    assert (grid.width, grid.height) == (6, 4)
    assert grid.world_to_cell(-1.0, -2.0) == (0, 0)
    assert grid.world_to_cell(0.76, -1.4) == (1, 3)
    assert grid.cell_to_world(1, 3) == pytest.approx((0.75, -1.25))
    assert not grid.in_bounds(4, 0)
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(0.0, Pose2D(), np.zeros((2, 2)))


def test_depth_image_shape_must_match_intrinsics():
    k = CameraIntrinsics.from_fov(320, 240, 58.4, 45.5)
    assert k.fx == pytest.approx(160 / math.tan(math.radians(29.2)))
    DepthImage(Header(0, "camera_depth"), np.ones((240, 320)), k)
    with pytest.raises(ValueError, match="does not match"):
        DepthImage(Header(0, "camera_depth"), np.ones((320, 240)), k)


def test_path_length():
    path = Path(Header(0, "map"), [[0, 0], [3, 4], [3, 5]])
    assert len(path) == 3 and path.length == pytest.approx(6.0)
