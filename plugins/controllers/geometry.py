"""Path and frame helpers shared by the local planner, the trackers and the fusion policies.

- :func:`scan_to_frame`: a LaserScan's returns as points in the map (or any parent) frame;
- :func:`densify` / :func:`turning_points`: resample a polyline, or keep only its corners;
- :class:`PathCursor`: where the robot is along a path (arc length, cross-track error, tangent),
  with monotone progress so that a path that doubles back does not make the cursor jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from trenchbot.core.errors import ControllerError
from trenchbot.core.messages import FloatArray, LaserScan, Pose2D
from trenchbot.core.profile import Mount


def mount_pose(mount: Mount) -> Pose2D:
    """A sensor mount reduced to the plane (x, y, yaw) in ``base_link``."""
    return Pose2D(mount.x, mount.y, math.radians(mount.yaw_deg))


def scan_to_frame(scan: LaserScan, robot_pose: Pose2D, sensor_mount: Pose2D | None = None) -> FloatArray:
    """Valid returns of ``scan`` as (N, 2) points in the frame ``robot_pose`` is expressed in."""
    sensor = robot_pose.compose(sensor_mount) if sensor_mount is not None else robot_pose
    mask = scan.valid_mask
    angles = scan.angles[mask] + sensor.yaw
    ranges = scan.ranges[mask].astype(np.float64)
    return np.column_stack((sensor.x + ranges * np.cos(angles), sensor.y + ranges * np.sin(angles)))


def to_body(points: FloatArray, pose: Pose2D) -> FloatArray:
    """Points in the parent frame -> the frame of ``pose`` (x forward, y left)."""
    if points.size == 0:
        return np.zeros((0, 2))
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    d = points - np.array([pose.x, pose.y])
    return np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))


def to_parent(points: FloatArray, pose: Pose2D) -> FloatArray:
    """Points in the frame of ``pose`` -> its parent frame (the inverse of :func:`to_body`)."""
    if points.size == 0:
        return np.zeros((0, 2))
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return np.column_stack((pose.x + c * points[:, 0] - s * points[:, 1], pose.y + s * points[:, 0] + c * points[:, 1]))


def validate_points(points: FloatArray, what: str = "path") -> FloatArray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        raise ControllerError(f"{what} is empty")
    if not np.all(np.isfinite(pts)):
        raise ControllerError(f"{what} holds non-finite coordinates")
    return pts


def drop_duplicates(points: FloatArray, eps: float = 1e-9) -> FloatArray:
    """Remove consecutive points closer than ``eps``."""
    if len(points) < 2:
        return points
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > eps
    return points[keep]


def densify(points: FloatArray, spacing: float) -> FloatArray:
    """Resample a polyline so that no two consecutive points are more than ``spacing`` apart.

    Every original vertex is kept (so turning points survive).
    """
    pts = drop_duplicates(validate_points(points))
    if len(pts) < 2:
        return pts.copy()
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    counts = np.maximum(1, np.ceil(lengths / spacing).astype(np.int64))
    total = int(counts.sum())
    seg_index = np.repeat(np.arange(len(seg)), counts)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    frac = (np.arange(total) - np.repeat(starts, counts)) / np.repeat(counts, counts)
    out = pts[seg_index] + seg[seg_index] * frac[:, None]
    return np.vstack((out, pts[-1:]))


def turning_points(points: FloatArray, angle_tol: float = math.radians(2.0)) -> FloatArray:
    """The start, every vertex where the heading changes by more than ``angle_tol``, and the end.

    What the traditional fusion uses as local-planning waypoints ("delete the redundant points").
    """
    pts = drop_duplicates(validate_points(points))
    if len(pts) <= 2:
        return pts.copy()
    headings = np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0]))
    turn = np.abs((np.diff(headings) + np.pi) % (2 * np.pi) - np.pi)
    keep = np.concatenate(([True], turn > angle_tol, [True]))
    return pts[keep]


def inflection_count(points: FloatArray, angle_tol: float = math.radians(2.0)) -> int:
    """Interior vertices where the heading changes (benchmarks.md's inflection points)."""
    return max(0, len(turning_points(points, angle_tol)) - 2)


def polyline_length(points: FloatArray) -> float:
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


@dataclass(slots=True, frozen=True)
class Projection:
    """The robot's place on a path."""

    s: float  # arc length of the closest point (m)
    index: int  # segment index of the closest point
    point: tuple[float, float]
    cross_track: float  # signed distance, positive when the robot is left of the path
    tangent: float  # path heading at the closest point (rad)


class PathCursor:
    """Progress along a polyline. ``project`` searches a window around the last projection."""

    def __init__(self, points: FloatArray, *, search_back_m: float = 0.5, search_ahead_m: float = 3.0) -> None:
        pts = drop_duplicates(validate_points(points))
        if len(pts) == 1:
            pts = np.vstack((pts, pts + 1e-6))
        self.points = pts
        seg = np.diff(pts, axis=0)
        self._seg = seg
        self._seg_len = np.linalg.norm(seg, axis=1)
        self.s = np.concatenate(([0.0], np.cumsum(self._seg_len)))
        self.length = float(self.s[-1])
        self._headings = np.arctan2(seg[:, 1], seg[:, 0])
        self.search_back_m = search_back_m
        self.search_ahead_m = search_ahead_m
        self.progress = 0.0  # arc length of the last projection

    def reset(self, s: float = 0.0) -> None:
        self.progress = float(np.clip(s, 0.0, self.length))

    def project(self, x: float, y: float, *, update: bool = True, global_search: bool = False) -> Projection:
        """Closest point of the path within [progress - back, progress + ahead] (or all of it)."""
        if global_search:
            lo, hi = 0, len(self._seg)
        else:
            lo = int(np.searchsorted(self.s, self.progress - self.search_back_m, side="right")) - 1
            hi = int(np.searchsorted(self.s, self.progress + self.search_ahead_m, side="right"))
            lo, hi = max(lo, 0), min(max(hi, lo + 1), len(self._seg))
        a = self.points[lo:hi]
        d = self._seg[lo:hi]
        lengths_sq = np.maximum(self._seg_len[lo:hi] ** 2, 1e-18)
        t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / lengths_sq, 0.0, 1.0)
        px = a[:, 0] + t * d[:, 0]
        py = a[:, 1] + t * d[:, 1]
        dist = np.hypot(x - px, y - py)
        k = int(np.argmin(dist))
        i = lo + k
        s = float(self.s[i] + t[k] * self._seg_len[i])
        cross = float(d[k, 0] * (y - a[k, 1]) - d[k, 1] * (x - a[k, 0])) / max(float(self._seg_len[i]), 1e-9)
        if update:
            self.progress = max(self.progress, s) if not global_search else s
        return Projection(s, i, (float(px[k]), float(py[k])), cross, float(self._headings[i]))

    def point_at(self, s: float) -> tuple[float, float]:
        s = float(np.clip(s, 0.0, self.length))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self._seg) - 1))
        t = (s - self.s[i]) / max(float(self._seg_len[i]), 1e-12)
        p = self.points[i] + self._seg[i] * t
        return float(p[0]), float(p[1])

    def heading_at(self, s: float) -> float:
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self._seg) - 1))
        return float(self._headings[i])

    def remaining(self, s: float | None = None) -> float:
        return self.length - (self.progress if s is None else s)

    def distance_to(self, xy: FloatArray) -> FloatArray:
        """Distance from each of the (N, 2) points to the whole polyline (vectorised)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if xy.shape[0] == 0:
            return np.zeros(0)
        a = self.points[:-1][None, :, :]
        d = self._seg[None, :, :]
        rel = xy[:, None, :] - a
        t = np.clip(np.sum(rel * d, axis=2) / np.maximum(self._seg_len**2, 1e-18)[None, :], 0.0, 1.0)
        closest = a + t[:, :, None] * d
        return np.min(np.linalg.norm(xy[:, None, :] - closest, axis=2), axis=1)
