"""Analytic ray-casting of tiny scenes for the perception tests (independent of trenchbot.sim).

A scene is a level floor (z = 0), axis-aligned boxes and horizontal cylinders lying along y (a
cable hung across the trench), in the robot's base frame. The robot tilts about its base_link
origin by (roll, pitch); the depth camera sits on its mount. Depth is the optical z of the
first hit, as a depth camera reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from trenchbot.core.messages import Attitude, CameraIntrinsics, DepthImage, Header
from trenchbot.core.profile import Mount
from trenchbot.plugins.perception.pseudo_laser_common import BODY_FROM_OPTICAL

# Orbbec Astra Pro depth in the paper's 240 x 320 mode (58.4 x 45.5 deg field of view).
ASTRA_QVGA = CameraIntrinsics.from_fov(320, 240, 58.4, 45.5)


@dataclass
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass
class Cable:
    """A cylinder along y at (x, z) with radius r, from y0 to y1."""

    x: float
    z: float
    radius: float
    y0: float = -5.0
    y1: float = 5.0


@dataclass
class Scene:
    boxes: list[Box] = field(default_factory=list)
    cables: list[Cable] = field(default_factory=list)
    floor: bool = True


def camera_rays(
    k: CameraIntrinsics, mount: Mount, roll: float = 0.0, pitch: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Camera origin (3,) and per-pixel ray directions (H, W, 3) in the level frame; ray z_optical = 1."""
    tilt = Attitude(roll, pitch, 0.0).as_matrix()
    m = mount.transform().as_matrix()
    rot = tilt @ m[:3, :3] @ BODY_FROM_OPTICAL
    origin = tilt @ m[:3, 3]
    cols, rows = np.meshgrid(np.arange(k.width), np.arange(k.height))
    optical = np.stack([(cols - k.cx) / k.fx, (rows - k.cy) / k.fy, np.ones_like(cols, dtype=float)], axis=-1)
    return origin, optical @ rot.T


def render_depth(
    scene: Scene,
    *,
    k: CameraIntrinsics = ASTRA_QVGA,
    mount: Mount | None = None,
    roll: float = 0.0,
    pitch: float = 0.0,
    stamp: float = 0.0,
    range_max: float = 8.0,
) -> DepthImage:
    mount = mount or Mount(x=0.22, z=0.25)
    o, d = camera_rays(k, mount, roll, pitch)
    t = np.full(d.shape[:2], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if scene.floor:
            tf = np.where(d[..., 2] < -1e-12, -o[2] / d[..., 2], np.inf)
            t = np.minimum(t, tf)
        for box in scene.boxes:
            lo, hi = np.array(box.lo), np.array(box.hi)
            t1 = (lo - o) / d
            t2 = (hi - o) / d
            tnear = np.max(np.minimum(t1, t2), axis=-1)
            tfar = np.min(np.maximum(t1, t2), axis=-1)
            hit = (tnear <= tfar) & (tfar > 0)
            t = np.where(hit, np.minimum(t, np.where(tnear > 0, tnear, tfar)), t)
        for cab in scene.cables:
            px, pz = o[0] - cab.x, o[2] - cab.z
            a = d[..., 0] ** 2 + d[..., 2] ** 2
            b = 2 * (px * d[..., 0] + pz * d[..., 2])
            c = px**2 + pz**2 - cab.radius**2
            disc = b * b - 4 * a * c
            tc = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
            y = o[1] + tc * d[..., 1]
            hit = (disc >= 0) & (tc > 0) & (y >= cab.y0) & (y <= cab.y1)
            t = np.where(hit, np.minimum(t, tc), t)
    depth = np.where(np.isfinite(t) & (t <= range_max), t, 0.0).astype(np.float32)
    return DepthImage(Header(stamp, "camera_depth_optical"), depth, k, range_min=0.6, range_max=range_max)


def cable_range_at_bearing(cable: Cable, bearing: float) -> float:
    """Planar range from base_link to the cable's near side along ``bearing`` (rad)."""
    return (cable.x - cable.radius) / math.cos(bearing)


def wall_range_at_bearing(x_face: float, bearing: float) -> float:
    return x_face / math.cos(bearing)
