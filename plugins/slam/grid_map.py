"""A growing log-odds occupancy grid, filled from scans by vectorised ray casting."""

from __future__ import annotations

import math

import numpy as np
from trenchbot.core.messages import LaserScan, OccupancyGrid, Pose2D


class LogOddsGrid:
    """Log-odds occupancy in a grid that grows in blocks as the robot explores.

    ``insert_scan`` marks the cells along each beam free and the end cell occupied (beams with
    no return mark free space up to ``max_free_range``; returns beyond ``max_hit_range`` mark free
    space up to that range and no hit).
    """

    def __init__(
        self,
        resolution: float = 0.05,
        *,
        hit: float = 0.85,
        miss: float = -0.4,
        clamp: float = 8.0,
        block: int = 128,
        max_free_range: float = 6.0,
        max_hit_range: float = 30.0,
    ) -> None:
        self.resolution = resolution
        self.hit, self.miss, self.clamp = hit, miss, clamp
        self.block = block
        self.max_free_range = max_free_range
        self.max_hit_range = max_hit_range
        self.logodds = np.zeros((block, block), dtype=np.float32)
        self.origin_cell = np.array([-block // 2, -block // 2])  # (col, row) of logodds[0, 0]

    def copy(self) -> LogOddsGrid:
        out = LogOddsGrid.__new__(LogOddsGrid)
        out.__dict__.update(self.__dict__)
        out.logodds = self.logodds.copy()
        out.origin_cell = self.origin_cell.copy()
        return out

    def _ensure(self, cols: np.ndarray, rows: np.ndarray) -> None:
        lo = np.array([cols.min(), rows.min()])
        hi = np.array([cols.max(), rows.max()])
        start = self.origin_cell
        end = start + np.array([self.logodds.shape[1], self.logodds.shape[0]])
        if (lo >= start).all() and (hi < end).all():
            return
        new_start = np.minimum(start, (lo // self.block) * self.block)
        new_end = np.maximum(end, (hi // self.block + 1) * self.block)
        grown = np.zeros((new_end[1] - new_start[1], new_end[0] - new_start[0]), dtype=np.float32)
        off = start - new_start
        grown[off[1] : off[1] + self.logodds.shape[0], off[0] : off[0] + self.logodds.shape[1]] = self.logodds
        self.logodds = grown
        self.origin_cell = new_start

    def insert_scan(self, sensor_pose: Pose2D, scan: LaserScan, *, step: int = 1,
                    no_hit: np.ndarray | None = None) -> None:
        """Fuse one scan seen from ``sensor_pose`` (the LIDAR's pose in the map frame).

        Beams flagged in ``no_hit`` (moving things) mark free space up to their return, no hit.
        """
        ranges = scan.ranges[::step].astype(np.float64)
        angles = scan.angles[::step] + sensor_pose.yaw
        valid = scan.valid_mask[::step]
        passing = np.zeros_like(valid) if no_hit is None else (valid & np.asarray(no_hit, dtype=bool)[::step])
        # beams longer than max_hit_range: free space up to it, no hit (far returns smear the map)
        far = valid & (ranges > self.max_hit_range)
        valid = valid & ~far
        free_len = np.where(valid, ranges, np.minimum(self.max_free_range, scan.range_max))
        free_len = np.where(far, self.max_hit_range, free_len)
        free_len = np.where(np.isfinite(free_len), free_len, 0.0)
        res = self.resolution
        ox, oy = sensor_pose.x / res, sensor_pose.y / res
        n_samples = math.ceil(free_len.max() / res) + 1 if free_len.size else 1
        t = np.arange(n_samples, dtype=np.float64)[None, :]
        lens = free_len[:, None] / res
        keep = t < lens - 0.5
        xs = ox + np.cos(angles)[:, None] * t
        ys = oy + np.sin(angles)[:, None] * t
        free_c = np.floor(xs[keep]).astype(np.int64)
        free_r = np.floor(ys[keep]).astype(np.int64)
        hits = valid & ~passing
        hit_c = np.floor(ox + np.cos(angles[hits]) * ranges[hits] / res).astype(np.int64)
        hit_r = np.floor(oy + np.sin(angles[hits]) * ranges[hits] / res).astype(np.int64)
        all_c = np.concatenate([free_c, hit_c, [math.floor(ox)]])
        all_r = np.concatenate([free_r, hit_r, [math.floor(oy)]])
        self._ensure(all_c, all_r)
        shape = self.logodds.shape
        free_idx = np.unique((free_r - self.origin_cell[1]) * shape[1] + (free_c - self.origin_cell[0]))
        hit_idx = np.unique((hit_r - self.origin_cell[1]) * shape[1] + (hit_c - self.origin_cell[0]))
        free_idx = np.setdiff1d(free_idx, hit_idx, assume_unique=True)
        flat = self.logodds.reshape(-1)
        flat[free_idx] += self.miss
        flat[hit_idx] += self.hit
        np.clip(flat, -self.clamp, self.clamp, out=flat)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) indices into ``logodds`` of map-frame points (N, 2)."""
        c = np.floor(xy[:, 0] / self.resolution).astype(np.int64) - self.origin_cell[0]
        r = np.floor(xy[:, 1] / self.resolution).astype(np.int64) - self.origin_cell[1]
        inside = (r >= 0) & (r < self.logodds.shape[0]) & (c >= 0) & (c < self.logodds.shape[1])
        return np.where(inside, r, 0), np.where(inside, c, 0), inside

    def probabilities(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.logodds))

    def to_occupancy_grid(self, *, frame_id: str = "map", stamp: float = 0.0) -> OccupancyGrid:
        """ROS convention: -1 unknown (never observed), else 0..100 occupancy probability."""
        data = np.round(self.probabilities() * 100).astype(np.int8)
        data[self.logodds == 0] = -1
        origin = Pose2D(self.origin_cell[0] * self.resolution, self.origin_cell[1] * self.resolution, 0.0)
        return OccupancyGrid(self.resolution, origin, data, frame_id=frame_id, stamp=stamp)
