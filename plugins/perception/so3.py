"""Rotation helpers on SO(3): hat, exponential and logarithm maps, right Jacobian.

Small, dependency-free (numpy only) and used by the IMU pre-integration, the attitude EKF and
the LIDAR de-skew. Rotation vectors are axis * angle (rad); matrices rotate column vectors.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

Vec3 = npt.NDArray[np.float64]
Mat3 = npt.NDArray[np.float64]

_SMALL = 1e-8


def hat(v: npt.ArrayLike) -> Mat3:
    """The skew-symmetric matrix ``[v]x`` with ``hat(v) @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp(phi: npt.ArrayLike) -> Mat3:
    """Rodrigues' formula: the rotation matrix of rotation vector ``phi``."""
    phi = np.asarray(phi, dtype=np.float64).reshape(3)
    angle = math.sqrt(float(phi @ phi))
    k = hat(phi)
    if angle < _SMALL:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + (math.sin(angle) / angle) * k + ((1.0 - math.cos(angle)) / angle**2) * (k @ k)


def log(rotation: npt.ArrayLike) -> Vec3:
    """The rotation vector of a rotation matrix (inverse of :func:`exp`, angle in [0, pi])."""
    r = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    cos_angle = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-6:
        return 0.5 * vee
    if math.pi - angle < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        sym = (r + np.eye(3)) / 2.0
        column = int(np.argmax(np.diag(sym)))
        axis = sym[:, column] / math.sqrt(max(sym[column, column], _SMALL))
        if float(axis @ vee) < 0:
            axis = -axis
        return angle * axis / np.linalg.norm(axis)
    return (angle / (2.0 * math.sin(angle))) * vee


def right_jacobian(phi: npt.ArrayLike) -> Mat3:
    """Right Jacobian of SO(3): ``exp(phi + d) ~= exp(phi) exp(Jr(phi) d)`` (Forster et al. 2017, eq. 8)."""
    phi = np.asarray(phi, dtype=np.float64).reshape(3)
    angle = math.sqrt(float(phi @ phi))
    k = hat(phi)
    if angle < 1e-5:
        return np.eye(3) - 0.5 * k + (k @ k) / 6.0
    return (
        np.eye(3)
        - ((1.0 - math.cos(angle)) / angle**2) * k
        + ((angle - math.sin(angle)) / angle**3) * (k @ k)
    )


def normalize(rotation: npt.ArrayLike) -> Mat3:
    """The nearest rotation matrix (SVD), to remove drift after many products."""
    u, _, vt = np.linalg.svd(np.asarray(rotation, dtype=np.float64).reshape(3, 3))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] = -u[:, -1]
        r = u @ vt
    return np.asarray(r, dtype=np.float64)


def yaw_of(rotation: npt.ArrayLike) -> float:
    """Heading (rad) of a rotation matrix, Z-Y-X convention (as ``Attitude``)."""
    r = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    return math.atan2(r[1, 0], r[0, 0])


def roll_pitch_yaw(rotation: npt.ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, intrinsic Z-Y-X as ``trenchbot.core.messages.Attitude``."""
    r = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw
