"""Placing an IR hot spot: pixel ray cut by the wall fitted to the scan (or the wall model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.messages import Attitude, CameraIntrinsics, Header, LaserScan, Transform3D
from trenchbot.plugins.inspection.hotspot import OPTICAL_TO_BODY, locate_hot_spot

K = CameraIntrinsics.from_fov(160, 120, 57.0, 44.0)
CAMERA = Transform3D(0.20, 0.0, 0.30)


def project(point: np.ndarray, camera: Transform3D = CAMERA) -> tuple[float, float]:
    m = camera.as_matrix()
    body = m[:3, :3].T @ (point - m[:3, 3])
    opt = OPTICAL_TO_BODY.T @ body
    return K.cy + K.fy * opt[1] / opt[2], K.cx + K.fx * opt[0] / opt[2]  # row, col


def corridor_scan(half_width: float, yaw: float = 0.0, beams: int = 720) -> LaserScan:
    """A scan of a straight corridor (walls at +-half_width) from the origin, robot turned by ``yaw``."""
    inc = 2 * math.pi / beams
    angles = -math.pi + np.arange(beams) * inc
    sin = np.sin(angles + yaw)
    with np.errstate(divide="ignore"):
        r = np.minimum(np.where(sin > 1e-9, half_width / sin, np.inf), np.where(sin < -1e-9, -half_width / sin, np.inf))
    r[r > 12.0] = np.nan
    return LaserScan(Header(0.0, "laser"), -math.pi, -math.pi + (beams - 1) * inc, inc, 0.0, 0.1, 0.15, 12.0,
                     r.astype(np.float32))


@pytest.mark.parametrize("target", [(3.0, 0.55, 0.75), (6.5, -0.55, 0.9), (1.6, 0.55, 0.45)])
def test_a_wall_point_is_found_again_from_its_pixel(target: tuple[float, float, float]) -> None:
    point = np.array(target)
    row, col = project(point)
    fix = locate_hot_spot(row, col, K, CAMERA, scan=corridor_scan(0.55), half_width=None)
    assert fix is not None and fix.method == "scan"
    assert np.allclose([fix.x, fix.y, fix.z], point, atol=0.02)


def test_the_wall_fit_absorbs_the_robots_angle_to_the_trench() -> None:
    yaw = math.radians(8.0)  # robot turned left; walls run at -8 deg in its frame
    c, s = math.cos(-yaw), math.sin(-yaw)
    world = np.array([5.0, 0.6, 0.8])  # on the left wall, trench frame
    robot = np.array([c * world[0] - s * world[1], s * world[0] + c * world[1], world[2]])
    fix = locate_hot_spot(*project(robot), K, CAMERA, scan=corridor_scan(0.6, yaw=yaw), half_width=None)
    assert fix is not None and np.allclose([fix.x, fix.y], robot[:2], atol=0.05)


def test_wall_model_without_a_scan_and_none_for_the_floor() -> None:
    point = np.array([4.0, -0.6, 0.7])
    fix = locate_hot_spot(*project(point), K, CAMERA, scan=None, half_width=0.6)
    assert fix is not None and fix.method == "wall-model"
    assert np.allclose([fix.x, fix.y, fix.z], point, atol=0.02)
    assert locate_hot_spot(*project(point), K, CAMERA, scan=None, half_width=None) is None
    # a pixel on the image centre column looks straight ahead: it meets no wall
    assert locate_hot_spot(60.0, K.cx, K, CAMERA, half_width=0.6) is None


def test_a_pitched_camera_is_taken_into_account() -> None:
    camera = Transform3D(0.2, 0.0, 0.3, Attitude(0.0, math.radians(10.0), 0.0))  # nose down
    point = np.array([3.0, 0.6, 0.5])
    fix = locate_hot_spot(*project(point, camera), K, camera, scan=corridor_scan(0.6), half_width=None)
    assert fix is not None and np.allclose([fix.x, fix.y, fix.z], point, atol=0.02)


def test_depth_places_a_spot_on_the_surface_the_depth_camera_sees() -> None:
    from trenchbot.core.messages import DepthImage
    from trenchbot.plugins.inspection.hotspot import locate_with_depth

    depth_mount = Transform3D(0.22, 0.0, 0.25)
    kd = CameraIntrinsics.from_fov(80, 60, 58.0, 45.0)
    wall = np.full((60, 80), 3.0, dtype=np.float32)  # a wall 3 m in front of the depth camera
    image = DepthImage(Header(0.0, "camera_depth"), wall, kd)
    point = np.array([3.22, 0.4, 0.6])  # on that wall, up and to the left
    fix = locate_with_depth(*project(point), K, CAMERA, image, depth_mount)
    assert fix is not None and fix.method == "depth"
    assert np.allclose([fix.x, fix.y, fix.z], point, atol=0.05)
    assert locate_with_depth(*project(point), K, CAMERA, DepthImage(Header(0.0, "d"), wall * 0, kd), depth_mount) is None
