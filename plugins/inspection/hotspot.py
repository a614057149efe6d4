"""Place an IR hot spot on the map: the hottest pixel's ray, cut by the trench wall the LIDAR sees.

The thermal camera gives a direction, not a distance. The ray through the hottest pixel (pinhole
model from the image size and the camera's field of view, then the camera's mount on the robot)
is cut by the wall on its side. The wall is a straight line fitted to the latest LIDAR scan's
points on that side, from the camera to ``wall_fit_m`` ahead, both walls sharing one slope (trench walls are vertical, so the wall
the LIDAR sees at 0.16 m is the wall the camera sees higher up; the fit also absorbs the robot's
angle to the walls). Without enough scan points it falls back to a wall at ``half_width`` on that
side. The result is the hot spot's position in the robot frame; the monitor turns it into map
coordinates and chainage. A spot on the floor or the cover (a ray that meets no wall) is not placed.

With a depth image (:func:`locate_with_depth`) the ray is cut by the surface the depth camera sees
instead, which also places hot spots that are not on a wall (a cable lying on a bracket, 0.1-0.2 m
inboard of the wall, where the wall model overshoots by metres at a grazing angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from trenchbot.core.messages import CameraIntrinsics, DepthImage, FloatArray, LaserScan, Transform3D

# optical (z forward, x right, y down) -> camera body (x forward, y left, z up)
OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(slots=True, frozen=True)
class HotSpotFix:
    """Hot spot position in the robot frame (m) and how it was found (``scan`` or ``wall-model``)."""

    x: float
    y: float
    z: float
    method: str


def pixel_ray(row: float, col: float, intrinsics: CameraIntrinsics, mount: Transform3D) -> tuple[FloatArray, FloatArray]:
    """(origin, unit direction) of a pixel's ray in the robot frame."""
    d_opt = np.array([(col - intrinsics.cx) / intrinsics.fx, (row - intrinsics.cy) / intrinsics.fy, 1.0])
    m = mount.as_matrix()
    d = m[:3, :3] @ (OPTICAL_TO_BODY @ d_opt)
    return m[:3, 3].copy(), d / np.linalg.norm(d)


def locate_hot_spot(
    row: float,
    col: float,
    intrinsics: CameraIntrinsics,
    camera: Transform3D,
    *,
    scan: LaserScan | None = None,
    lidar: Transform3D | None = None,
    half_width: float | None = 0.6,
    wall_fit_m: float = 8.0,
    min_wall_offset: float = 0.25,
    max_range: float = 12.0,
) -> HotSpotFix | None:
    """Where the ray through pixel (row, col) meets the trench (robot frame), or None."""
    origin, d = pixel_ray(row, col, intrinsics, camera)
    horiz = math.hypot(d[0], d[1])
    if horiz < 1e-6:
        return None
    u = d[:2] / horiz  # horizontal unit direction
    lines: list[tuple[float, float, str]] = []  # walls y = a x + b (robot frame), how they were found
    base = None
    if scan is not None:
        pts = scan.points()
        if len(pts):
            lx, ly, lyaw = (lidar.x, lidar.y, lidar.attitude.yaw) if lidar is not None else (0.0, 0.0, 0.0)
            c, s = math.cos(lyaw), math.sin(lyaw)
            base = np.column_stack((lx + c * pts[:, 0] - s * pts[:, 1], ly + s * pts[:, 0] + c * pts[:, 1]))
    fitted = _fit_walls(base, origin[0], wall_fit_m, min_wall_offset) if base is not None else {}
    for side in (1.0, -1.0):
        if side in fitted:
            lines.append((*fitted[side], "scan"))
        elif half_width is not None:
            lines.append((0.0, side * half_width, "wall-model"))
    best: tuple[float, str] | None = None  # the first wall the ray meets
    for a, b, how in lines:
        denom = u[1] - a * u[0]
        if abs(denom) < 1e-9:
            continue
        dist = (a * origin[0] + b - origin[1]) / denom
        if 0 < dist <= max_range and (best is None or dist < best[0]):
            best = (dist, how)
    if best is None:
        return None
    dist, method = best
    p = origin + (dist / horiz) * d
    return HotSpotFix(float(p[0]), float(p[1]), float(p[2]), method)


def _fit_walls(points: FloatArray, x0: float, length: float, min_offset: float) -> dict[float, tuple[float, float]]:
    """Walls as lines y = a x + b (side +1 left, -1 right) fitted to the scan points ahead of ``x0``.

    A first fit on the points up to 3 m ahead (where left and right cannot be confused even when
    the robot is at an angle to the trench) picks the inliers (within 0.1 m) out to ``length``; the
    final fit gives both walls one slope (a trench's walls are parallel), which halves the slope's
    error; far along the ray a small slope error moves the intersection a lot.
    """
    ahead = (points[:, 0] > x0) & (points[:, 0] < x0 + length)
    near = ahead & (points[:, 0] < x0 + min(3.0, length))
    sides: dict[float, FloatArray] = {}
    for side in (1.0, -1.0):
        sel = near & (side * points[:, 1] > min_offset)
        if np.count_nonzero(sel) < 5:
            continue
        a, b = np.polyfit(points[sel, 0], points[sel, 1], 1)
        inliers = ahead & (np.abs(points[:, 1] - (a * points[:, 0] + b)) < 0.1)
        sides[side] = points[inliers] if np.count_nonzero(inliers) >= 5 else points[sel]
    if len(sides) == 2:
        left, right = sides[1.0], sides[-1.0]
        xs = np.concatenate((left[:, 0], right[:, 0]))
        design = np.column_stack((xs, np.r_[np.ones(len(left)), np.zeros(len(right))],
                                  np.r_[np.zeros(len(left)), np.ones(len(right))]))
        (a, b_left, b_right), *_ = np.linalg.lstsq(design, np.concatenate((left[:, 1], right[:, 1])), rcond=None)
        if abs(b_left - b_right) > 0.2:
            return {1.0: (float(a), float(b_left)), -1.0: (float(a), float(b_right))}
    out = {}
    for side, pts in sides.items():
        a, b = np.polyfit(pts[:, 0], pts[:, 1], 1)
        out[side] = (float(a), float(b))
    return out


def locate_with_depth(
    row: float,
    col: float,
    intrinsics: CameraIntrinsics,
    camera: Transform3D,
    depth: DepthImage,
    depth_mount: Transform3D,
    *,
    max_range: float = 10.0,
    step: float = 0.02,
    tolerance: float = 0.05,
) -> HotSpotFix | None:
    """Where the IR pixel's ray meets the first surface the depth camera sees (robot frame), or None.

    The ray is marched in ``step`` increments; each point is projected into the depth image, and
    the first point at or behind the measured depth (within ``tolerance``) is the surface. This
    places spots that are not on a wall (a hot cable on a bracket) where the wall model cannot.
    """
    origin, d = pixel_ray(row, col, intrinsics, camera)
    s = np.arange(max(step, 0.1), max_range, step)
    pts = origin[None, :] + s[:, None] * d[None, :]
    m = depth_mount.as_matrix()
    optical = (OPTICAL_TO_BODY.T @ (m[:3, :3].T @ (pts - m[:3, 3]).T)).T  # robot -> depth optical
    z = optical[:, 2]
    k = depth.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(k.cx + k.fx * optical[:, 0] / z)
        v = np.rint(k.cy + k.fy * optical[:, 1] / z)
    inside = (z > 0) & np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    if not inside.any():
        return None
    measured = np.full(len(s), np.nan)
    measured[inside] = depth.depth[v[inside].astype(np.int64), u[inside].astype(np.int64)]
    valid = inside & np.isfinite(measured) & (measured > 0)
    hit = np.nonzero(valid & (z >= measured - tolerance))[0]
    if hit.size == 0:
        return None
    p = pts[hit[0]]
    return HotSpotFix(float(p[0]), float(p[1]), float(p[2]), "depth")
