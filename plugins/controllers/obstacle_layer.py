"""The dynamic-obstacle layer: a rolling local grid of what the scans see, cleared by ray tracing.

Each scan raises the log-odds of the cells its returns fall in and lowers it in every cell a
beam passes through, so a cell that held a moving obstacle is cleared as soon as a beam crosses
it again (Nav2's obstacle layer clearing): no ghost obstacles. Cells not hit for
``persistence_s`` drop out as well (an obstacle that left the field of view of a narrow sensor).

The grid is a square window of ``size_m`` centred on the robot, aligned to the global cell
lattice (cell (i, j) covers [i, i+1) * resolution), and shifted as the robot moves.
"""

from __future__ import annotations

import math

import numpy as np
from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import FloatArray, LaserScan, OccupancyGrid, Pose2D


class ObstacleLayer:
    def __init__(
        self,
        *,
        resolution: float = 0.05,
        size_m: float = 10.0,
        hit: float = 1.0,
        miss: float = 0.7,
        clamp: float = 2.0,
        threshold: float = 0.6,
        persistence_s: float = 5.0,
        max_clear_range: float = 6.0,
    ) -> None:
        if resolution <= 0 or size_m <= 2 * resolution:
            raise ConfigError(f"obstacle layer: bad geometry (resolution {resolution}, size {size_m})")
        if not 0 < threshold <= clamp:
            raise ConfigError(f"obstacle layer: threshold {threshold} must lie in (0, clamp={clamp}]")
        self.resolution = resolution
        self.cells = math.ceil(size_m / resolution)
        self.hit, self.miss, self.clamp, self.threshold = hit, miss, clamp, threshold
        self.persistence_s = persistence_s
        self.max_clear_range = max_clear_range
        self.logodds = np.zeros((self.cells, self.cells), dtype=np.float32)
        self.last_hit = np.full((self.cells, self.cells), -np.inf)
        self.origin = np.array([0, 0], dtype=np.int64)  # global (col, row) of logodds[0, 0]
        self._centred = False
        self.stamp = 0.0

    # ------------------------------------------------------------------ window

    def recentre(self, x: float, y: float) -> None:
        """Keep the window centred on (x, y); shifts the contents when the robot moved a quarter window."""
        res = self.resolution
        want = np.array([math.floor(x / res), math.floor(y / res)], dtype=np.int64) - self.cells // 2
        if self._centred and np.all(np.abs(want - self.origin) < self.cells // 4):
            return
        if not self._centred:
            self.origin = want
            self._centred = True
            return
        shift = want - self.origin  # (dcol, drow)
        fresh = np.zeros_like(self.logodds)
        stamps = np.full_like(self.last_hit, -np.inf)
        n = self.cells
        src_c = slice(max(0, shift[0]), min(n, n + shift[0]))
        dst_c = slice(max(0, -shift[0]), min(n, n - shift[0]))
        src_r = slice(max(0, shift[1]), min(n, n + shift[1]))
        dst_r = slice(max(0, -shift[1]), min(n, n - shift[1]))
        if src_c.start < src_c.stop and src_r.start < src_r.stop:
            fresh[dst_r, dst_c] = self.logodds[src_r, src_c]
            stamps[dst_r, dst_c] = self.last_hit[src_r, src_c]
        self.logodds, self.last_hit, self.origin = fresh, stamps, want

    # ------------------------------------------------------------------ update

    def update(self, sensor_pose: Pose2D, scan: LaserScan, stamp: float | None = None) -> None:
        """Fuse one scan seen from ``sensor_pose`` (the sensor's pose in the map frame)."""
        self.stamp = float(scan.header.stamp if stamp is None else stamp)
        self.recentre(sensor_pose.x, sensor_pose.y)
        res = self.resolution
        valid = scan.valid_mask
        angles = scan.angles[valid] + sensor_pose.yaw
        ranges = scan.ranges[valid].astype(np.float64)
        cos, sin = np.cos(angles), np.sin(angles)
        ox, oy = sensor_pose.x / res, sensor_pose.y / res
        # cells the beams pass through (ray clearing), sampled every half cell, up to one cell short of the hit
        clear_len = np.minimum(ranges, self.max_clear_range) / res - 1.0
        n_samples = math.ceil(max(float(clear_len.max()) if clear_len.size else 0.0, 0.0) * 2) + 1
        t = np.arange(n_samples, dtype=np.float64)[None, :] * 0.5
        keep = t < clear_len[:, None]
        free_c = np.floor(ox + cos[:, None] * t)[keep].astype(np.int64) - self.origin[0]
        free_r = np.floor(oy + sin[:, None] * t)[keep].astype(np.int64) - self.origin[1]
        hit_c = np.floor(ox + cos * ranges / res).astype(np.int64) - self.origin[0]
        hit_r = np.floor(oy + sin * ranges / res).astype(np.int64) - self.origin[1]
        n = self.cells
        inside_f = (free_c >= 0) & (free_c < n) & (free_r >= 0) & (free_r < n)
        inside_h = (hit_c >= 0) & (hit_c < n) & (hit_r >= 0) & (hit_r < n)
        hit_idx = np.unique(hit_r[inside_h] * n + hit_c[inside_h])
        free_idx = np.unique(free_r[inside_f] * n + free_c[inside_f])
        free_idx = np.setdiff1d(free_idx, hit_idx, assume_unique=True)
        flat = self.logodds.reshape(-1)
        flat[free_idx] -= self.miss
        flat[hit_idx] += self.hit
        np.clip(flat, -self.clamp, self.clamp, out=flat)
        self.last_hit.reshape(-1)[hit_idx] = self.stamp

    def clear(self) -> None:
        self.logodds[:] = 0.0
        self.last_hit[:] = -np.inf

    # ------------------------------------------------------------------ queries

    def occupied_mask(self) -> np.ndarray:
        fresh = (self.stamp - self.last_hit) <= self.persistence_s
        return (self.logodds >= self.threshold) & fresh

    def occupied_points(self, centre: tuple[float, float] | None = None, radius: float | None = None) -> FloatArray:
        """Centres of the occupied cells, in the map frame (optionally within ``radius`` of ``centre``)."""
        rows, cols = np.nonzero(self.occupied_mask())
        res = self.resolution
        pts = np.column_stack(((cols + self.origin[0] + 0.5) * res, (rows + self.origin[1] + 0.5) * res))
        if centre is not None and radius is not None and len(pts):
            d2 = (pts[:, 0] - centre[0]) ** 2 + (pts[:, 1] - centre[1]) ** 2
            pts = pts[d2 <= radius * radius]
        return pts

    def to_occupancy_grid(self, *, frame_id: str = "map") -> OccupancyGrid:
        """The window as a ROS grid (100 occupied, 0 seen free, -1 never seen), for display and tests."""
        data = np.full(self.logodds.shape, -1, dtype=np.int8)
        data[self.logodds < 0] = 0
        data[self.occupied_mask()] = 100
        origin = Pose2D(self.origin[0] * self.resolution, self.origin[1] * self.resolution, 0.0)
        return OccupancyGrid(self.resolution, origin, data, frame_id=frame_id, stamp=self.stamp)


class StaticMask:
    """Which points are explained by a static map (the prior map or the SLAM map at plan time).

    A point counts as static when an occupied (or, optionally, unknown) map cell lies within
    ``margin`` of it; anything else the layer sees is a *new* obstacle.
    """

    def __init__(self, grid: OccupancyGrid, *, margin: float = 0.1, threshold: int = 65, unknown_static: bool = False):
        from scipy.ndimage import binary_dilation

        self.grid = grid
        mask = grid.occupied_mask(threshold, unknown_is_occupied=unknown_static)
        cells = math.ceil(margin / grid.resolution)
        if cells > 0 and mask.any():
            yy, xx = np.mgrid[-cells : cells + 1, -cells : cells + 1]
            structure = (xx**2 + yy**2) <= cells * cells
            mask = binary_dilation(mask, structure=structure)
        self.mask = mask
        self.unknown_static = unknown_static

    def is_static(self, points: FloatArray) -> np.ndarray:
        """Boolean per (N, 2) map-frame point. Points outside the map count as static only with unknown_static."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        g = self.grid
        c, s = math.cos(-g.origin.yaw), math.sin(-g.origin.yaw)
        dx, dy = points[:, 0] - g.origin.x, points[:, 1] - g.origin.y
        col = np.floor((c * dx - s * dy) / g.resolution).astype(np.int64)
        row = np.floor((s * dx + c * dy) / g.resolution).astype(np.int64)
        inside = (row >= 0) & (row < g.height) & (col >= 0) & (col < g.width)
        out = np.full(len(points), self.unknown_static, dtype=bool)
        out[inside] = self.mask[row[inside], col[inside]]
        return out
