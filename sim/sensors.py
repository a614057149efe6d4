"""What each sensor sees from a robot pose: noise-free LIDAR ranges, depth, thermal, environment.

These are plain functions of a :class:`~trenchbot.sim.scene.Scene`, a :class:`BodyPose` and a
sensor mount; the fake devices (``trenchbot.sim.devices``) add noise, rates and message headers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from trenchbot.core.messages import Attitude, CameraIntrinsics, FloatArray, Transform3D
from trenchbot.sim.raycast import cast_plane, render_depth, to_depth
from trenchbot.sim.scene import Scene

#: optical frame axes (z forward, x right, y down) expressed in a camera body frame (x forward, y left, z up)
OPTICAL_IN_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: Orbbec Astra Pro depth field of view as Orbbec publishes it (60 deg H x 49.5 deg V, 73 deg diagonal);
#: ../shared/docs/reference/hardware.md section 3 gives the mode (320 x 240, 30 fps, 0.6-8 m), not the FoV.
ASTRA_HFOV_DEG = 60.0
ASTRA_VFOV_DEG = 49.5


@dataclass(slots=True, frozen=True)
class BodyPose:
    """The 3D pose of ``base_link`` in the world: position of the point under the robot's centre
    on its track contact plane, and attitude (REP-103: positive pitch = nose down)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def rotation(self) -> FloatArray:
        return Attitude(self.roll, self.pitch, self.yaw).as_matrix()

    def sensor(self, mount: Transform3D) -> tuple[FloatArray, FloatArray]:
        """World position and rotation (columns = sensor axes) of a sensor on this body."""
        r = self.rotation()
        pos = np.array([self.x, self.y, self.z]) + r @ np.array([mount.x, mount.y, mount.z])
        return pos, r @ mount.attitude.as_matrix()


def scan_ranges(
    scene: Scene,
    pose: BodyPose,
    mount: Transform3D,
    t: float,
    *,
    beams: int = 720,
    angle_min: float = -math.pi,
    angle_increment: float | None = None,
    range_max: float = 12.0,
) -> FloatArray:
    """Exact distances (m, inf = no hit within range_max) of each beam of a planar scanner."""
    inc = angle_increment if angle_increment is not None else 2 * math.pi / beams
    origin, rot = pose.sensor(mount)
    angles = angle_min + np.arange(beams) * inc
    out = np.full(beams, np.inf)
    wrap = abs(beams * inc - 2 * math.pi) < 1e-6
    ranges = scene.chunks_near(origin, range_max + 0.5)
    e1, e2, n = (np.ascontiguousarray(rot[:, k]) for k in range(3))
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    cast_plane(scene.triangles, ranges, origin, e1, e2, n, cos_a, sin_a, angle_min, inc, wrap, range_max, out)
    dyn = scene.moving_triangles(t)
    if dyn.shape[0]:
        full = np.array([[0, dyn.shape[0]]], dtype=np.int64)
        cast_plane(dyn, full, origin, e1, e2, n, cos_a, sin_a, angle_min, inc, wrap, range_max, out)
    out[out > range_max] = np.inf
    return out


def inverse_depth(
    scene: Scene,
    pose: BodyPose,
    mount: Transform3D,
    intrinsics: CameraIntrinsics,
    t: float,
    *,
    near: float = 0.05,
    far: float = 10.0,
) -> np.ndarray:
    """1 / z of each pixel (0 = nothing within ``far``): the raw z-buffer, for the fake camera."""
    pos, rot_body = pose.sensor(mount)
    rot_optical = rot_body @ OPTICAL_IN_BODY
    world_to_optical = np.ascontiguousarray(rot_optical.T)
    inv = np.zeros((intrinsics.height, intrinsics.width))
    ids = _NO_IDS
    ranges = scene.chunks_near(pos, far + 0.5, rot_optical[:, 2])
    k = intrinsics
    render_depth(scene.triangles, ranges, world_to_optical, pos, k.fx, k.fy, k.cx, k.cy, near, far, inv, ids, 0, False)
    dyn = scene.moving_triangles(t)
    if dyn.shape[0]:
        full = np.array([[0, dyn.shape[0]]], dtype=np.int64)
        render_depth(dyn, full, world_to_optical, pos, k.fx, k.fy, k.cx, k.cy, near, far, inv, ids, 0, False)
    inv[inv < 1.0 / far] = 0.0
    return inv


_NO_IDS = np.zeros((1, 1), dtype=np.int64)


def depth_image(
    scene: Scene,
    pose: BodyPose,
    mount: Transform3D,
    intrinsics: CameraIntrinsics,
    t: float,
    *,
    near: float = 0.05,
    far: float = 10.0,
    with_ids: bool = False,
) -> tuple[FloatArray, np.ndarray | None, FloatArray, FloatArray]:
    """Exact z-depth (m, inf = nothing) of each pixel, plus the camera pose (position, world->optical)."""
    pos, rot_body = pose.sensor(mount)
    rot_optical = rot_body @ OPTICAL_IN_BODY  # columns: optical axes in the world
    world_to_optical = np.ascontiguousarray(rot_optical.T)
    inv = np.zeros((intrinsics.height, intrinsics.width))
    ids = np.full(inv.shape, -1, dtype=np.int64) if with_ids else _NO_IDS
    forward = rot_optical[:, 2]
    ranges = scene.chunks_near(pos, far + 0.5, forward)
    k = intrinsics
    render_depth(scene.triangles, ranges, world_to_optical, pos, k.fx, k.fy, k.cx, k.cy, near, far, inv, ids, 0, with_ids)
    dyn = scene.moving_triangles(t)
    if dyn.shape[0]:
        full = np.array([[0, dyn.shape[0]]], dtype=np.int64)
        render_depth(dyn, full, world_to_optical, pos, k.fx, k.fy, k.cx, k.cy, near, far, inv, ids, -10**9, with_ids)
    depth = to_depth(inv)
    depth[depth > far] = np.inf
    return depth, (ids if with_ids else None), pos, rot_optical


def backproject(depth: FloatArray, intrinsics: CameraIntrinsics, pos: FloatArray, rot_optical: FloatArray) -> FloatArray:
    """World points (H, W, 3) of a depth image (nan where depth is not finite)."""
    k = intrinsics
    cols = np.arange(k.width)
    rows = np.arange(k.height)
    x = (cols[None, :] - k.cx) / k.fx * depth
    y = (rows[:, None] - k.cy) / k.fy * depth
    cam = np.stack((x, y, depth), axis=-1)
    cam[~np.isfinite(depth)] = np.nan
    return cam @ rot_optical.T + pos


# --------------------------------------------------------------------------- fields


def temperature_at(scene: Scene, points: FloatArray) -> FloatArray:
    """Air/surface temperature (deg C) at world points (..., 3)."""
    w = scene.world.temperature
    pts = np.asarray(points, dtype=float)
    along = scene.raster.sample(scene.raster.along_filled, pts[..., 0], pts[..., 1])
    temp = w.ambient_c + w.gradient_c_per_m * along
    for x, y, z, peak, radius in scene.hot_spots:
        d2 = (pts[..., 0] - x) ** 2 + (pts[..., 1] - y) ** 2 + (pts[..., 2] - z) ** 2
        temp = temp + peak * np.exp(-d2 / (2 * radius * radius))
    return temp


def gas_at(scene: Scene, x: float, y: float) -> dict[str, float]:
    """Concentration of each species at a world position: CH4 %LEL, CO/H2S ppm, O2 %vol."""
    g = scene.world.gas
    out = {sp: float(g.background.get(sp, 20.9 if sp == "O2" else 0.0)) for sp in ("CH4", "CO", "H2S", "O2")}
    along = float(scene.raster.sample(scene.raster.along_filled, x, y))
    for src in g.sources:
        c = scene.channels[src.channel]
        src_along = c.s_offset + src.at if src.channel > 0 else src.at
        dist = abs(along - src_along)
        out[src.species] += src.peak * math.exp(-dist * dist / (2 * src.spread * src.spread))
    out["O2"] = max(0.0, out["O2"])
    for sp in ("CH4", "CO", "H2S"):
        out[sp] = max(0.0, out[sp])
    return out


def humidity_at(scene: Scene, x: float, y: float) -> float:
    h = scene.world.humidity
    along = float(scene.raster.sample(scene.raster.along_filled, x, y))
    value = h.ambient_percent
    for pool in scene.world.water:
        c = scene.channels[pool.channel]
        off = c.s_offset if pool.channel > 0 else 0.0
        dist = max(0.0, pool.start + off - along, along - pool.end - off)
        value = max(value, h.near_water_percent - (h.near_water_percent - h.ambient_percent) * min(1.0, dist / h.water_reach))
    return value


def water_depth_at(scene: Scene, x: float, y: float) -> float:
    return float(scene.raster.sample(scene.raster.water, x, y))
