"""Synthetic 2D worlds and sensor streams for the SLAM tests (no simulator needed)."""

from __future__ import annotations

import math

import numpy as np
from trenchbot.core.messages import Attitude, Header, ImuSample, LaserScan, Pose2D, WheelOdometry

GRAVITY = 9.80665


def room_segments() -> np.ndarray:
    """Walls of a 12 x 8 m room with a few boxes: (N, 4) segments x0 y0 x1 y1."""
    segs = [(-2, -4, 10, -4), (10, -4, 10, 4), (10, 4, -2, 4), (-2, 4, -2, -4)]
    for cx, cy, h in ((2.0, 2.0, 0.4), (5.0, -2.5, 0.5), (7.5, 1.5, 0.3), (0.5, -2.0, 0.3)):
        segs += [(cx - h, cy - h, cx + h, cy - h), (cx + h, cy - h, cx + h, cy + h),
                 (cx + h, cy + h, cx - h, cy + h), (cx - h, cy + h, cx - h, cy - h)]
    return np.array(segs, dtype=np.float64)


def corridor_segments(length: float = 40.0, width: float = 1.2, brackets: bool = True) -> np.ndarray:
    half = width / 2
    segs = [(-1, -half, length, -half), (-1, half, length, half), (-1, -half, -1, half), (length, -half, length, half)]
    if brackets:
        for x in np.arange(0.5, length, 1.0):
            segs += [(x, -half, x, -half + 0.2), (x, half, x, half - 0.2)]
    return np.array(segs, dtype=np.float64)


def cast(pose: Pose2D, segments: np.ndarray, beams: int = 360, fov: float = 2 * math.pi,
         max_range: float = 12.0) -> np.ndarray:
    """Ranges from ``pose`` to the nearest segment, per beam (nan = no return)."""
    angles = -fov / 2 + np.arange(beams) * (fov / beams if fov >= 2 * math.pi - 1e-9 else fov / (beams - 1))
    d = np.column_stack((np.cos(angles + pose.yaw), np.sin(angles + pose.yaw)))
    p = np.array([pose.x, pose.y])
    a, b = segments[:, :2], segments[:, 2:]
    e = b - a
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    ap = a[None, :, :] - p[None, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[..., 0] * e[None, :, 1] - ap[..., 1] * e[None, :, 0]) / denom
        u = (ap[..., 0] * d[:, None, 1] - ap[..., 1] * d[:, None, 0]) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    t = np.where(ok, t, np.inf).min(axis=1)
    t[t > max_range] = np.nan
    return t


def make_scan(stamp: float, ranges: np.ndarray, fov: float = 2 * math.pi, max_range: float = 12.0) -> LaserScan:
    n = ranges.size
    inc = fov / n if fov >= 2 * math.pi - 1e-9 else fov / (n - 1)
    return LaserScan(Header(stamp, "laser"), -fov / 2, -fov / 2 + inc * (n - 1), inc, 0.0, 0.1, 0.05, max_range,
                     ranges.astype(np.float32))


def drive(poses: list[Pose2D], segments: np.ndarray, *, rate: float = 10.0, noise: float = 0.005,
          odom_scale: float = 1.0, seed: int = 0, pitch: list[float] | None = None):
    """Messages (odometry, IMU at 10x the scan rate, scan) for a sequence of true poses."""
    rng = np.random.default_rng(seed)
    out = []
    odom = Pose2D()
    for k, pose in enumerate(poses):
        t = k / rate
        if k:
            step = poses[k - 1].between(pose)
            odom = odom.compose(Pose2D(step.x * odom_scale, step.y * odom_scale, step.yaw))
            yaw_rate = step.yaw * rate
            for j in range(10):
                ts = (k - 1) / rate + (j + 1) / (10 * rate)
                p = pitch[k] if pitch is not None else 0.0
                yaw = poses[k - 1].yaw + step.yaw * (j + 1) / 10
                out.append(ImuSample(Header(ts, "imu"), (0.0, 0.0, yaw_rate),
                                     (-GRAVITY * math.sin(p), 0.0, GRAVITY * math.cos(p)),
                                     Attitude(0.0, p, yaw) if pitch is not None else None))
        out.append(WheelOdometry(Header(t, "odom"), odom, 0.0, 0.0))
        ranges = cast(pose, segments) + rng.normal(0.0, noise, 360)
        out.append(make_scan(t, ranges))
    return out
