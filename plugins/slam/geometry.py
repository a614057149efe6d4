"""Vectorised SE(2) helpers on ``(x, y, yaw)`` arrays, shared by the front end and the pose graph."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from trenchbot.core.messages import Pose2D

Vec3 = npt.NDArray[np.float64]


def wrap(angle: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def rot(yaw: float) -> npt.NDArray[np.float64]:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def compose(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``a * b`` for poses (..., 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: npt.ArrayLike) -> npt.NDArray[np.float64]:
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([-c * a[..., 0] - s * a[..., 1], s * a[..., 0] - c * a[..., 1], wrap(-a[..., 2])], axis=-1)


def between(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``a^-1 * b``: the motion from ``a`` to ``b`` in ``a``'s frame."""
    return compose(inverse(a), b)


def transform_points(pose: npt.ArrayLike, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Points (N, 2) in the frame of ``pose`` moved to the parent frame."""
    p = np.asarray(pose, dtype=np.float64)
    c, s = np.cos(p[2]), np.sin(p[2])
    out = np.empty_like(points)
    out[:, 0] = c * points[:, 0] - s * points[:, 1] + p[0]
    out[:, 1] = s * points[:, 0] + c * points[:, 1] + p[1]
    return out


def to_array(pose: Pose2D) -> Vec3:
    return np.array([pose.x, pose.y, pose.yaw])


def to_pose(v: npt.ArrayLike) -> Pose2D:
    a = np.asarray(v, dtype=np.float64)
    return Pose2D(float(a[0]), float(a[1]), float(wrap(a[2])))
