"""The dynamic-obstacle layer: a rolling local grid of what the scans see, cleared by ray tracing.

Each scan raises the log-odds of the cells its returns fall in and lowers it in every cell a
beam passes through, so a cell that held a moving obstacle is cleared as soon as a beam crosses
it again (Nav2's obstacle layer clearing): no ghost obstacles. Cells not hit for
``persistence_s`` drop out as well (an obstacle that left the field of view of a narrow sensor).

*Held* returns: a fused scan's slots that came from the depth camera's pseudo-laser (something
the LIDAR plane passes under or over, such as a bracket arm at 0.3 m above the floor or a cable
hanging across the channel) mark their cells as held. A held cell stays an obstacle until the
camera sees through it (``hold_s`` is infinite by default; a finite one lets held cells expire):
a LIDAR beam crossing it says nothing about the height the camera saw, and a cell the camera no
longer sees (inside its minimum range, outside its field of view) is unseen, not free.

The camera's beams are traced from the camera (``held_origin``), not from the scan's origin: from
the robot's centre, 0.22 m behind the camera, their rays crossed a thin arm's cells on the way past
it. They clear only beyond ``held_blind`` (the camera's blind range: no pixel is valid nearer than
its minimum depth, 0.6 m for the Astra, so a ray through a nearer cell saw nothing there): a cable
0.5 m in front of the camera, on the ray to a bracket 1.5 m away, stays. ``see_through`` adds the
camera's view of slots where the fused scan kept the LIDAR's return: the camera saw the obstacle
band free up to its own return there (``+inf``: no obstacle at all along the slot, cleared up to
``max_clear_range``), so held cells on the way are cleared (its return marks nothing: the
LIDAR's does).

The grid is a square window of ``size_m`` centred on the robot, aligned to the global cell
lattice (cell (i, j) covers [i, i+1) * resolution), and shifted as the robot moves.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import FloatArray, LaserScan, OccupancyGrid, Pose2D


@numba.njit(cache=True)
def _trace_scan(
    logodds: np.ndarray, last_hit: np.ndarray, held_hit: np.ndarray, oxs: np.ndarray, oys: np.ndarray,
    cos: np.ndarray, sin: np.ndarray, ranges: np.ndarray, held: np.ndarray, clear_from: np.ndarray,
    marks: np.ndarray, max_clear: float, hit: float, miss: float, clamp: float, stamp: float, hold: float,
) -> None:  # pragma: no cover - compiled
    """Walk every beam (from its own origin) through the grid (Amanatides-Woo): cells passed get
    ``-miss`` once per scan, the cell of the return ``+hit``; a cell hit by any beam of this scan is not
    cleared by another. A held cell (hit by a held beam within ``hold`` s) is cleared by held beams
    only (``touched`` 3). A beam clears nothing nearer its origin than ``clear_from`` (cells), and one
    with ``marks`` False marks no hit (the camera's see-through beams)."""
    n = logodds.shape[0]
    touched = np.zeros((n, n), dtype=np.uint8)  # 1 passed, 2 hit, 3 passed by a held beam
    for b in range(ranges.shape[0]):
        r = ranges[b]
        ox, oy = oxs[b], oys[b]
        dx, dy = cos[b], sin[b]
        hx, hy = ox + dx * r, oy + dy * r
        hc, hr = int(math.floor(hx)), int(math.floor(hy))  # noqa: RUF046 - numba
        if marks[b] and math.isfinite(r) and 0 <= hc < n and 0 <= hr < n:
            touched[hr, hc] = 2
            if held[b]:
                held_hit[hr, hc] = stamp
        length = min(r, max_clear)
        c, row = int(math.floor(ox)), int(math.floor(oy))  # noqa: RUF046 - numba
        step_c = 1 if dx > 0 else -1
        step_r = 1 if dy > 0 else -1
        t_dc = abs(1.0 / dx) if dx != 0 else math.inf
        t_dr = abs(1.0 / dy) if dy != 0 else math.inf
        t_c = ((c + 1 - ox) if dx > 0 else (ox - c)) * t_dc if dx != 0 else math.inf
        t_r = ((row + 1 - oy) if dy > 0 else (oy - row)) * t_dr if dy != 0 else math.inf
        t = 0.0
        while t < length:
            if c == hc and row == hr:
                break
            if t < clear_from[b]:
                pass
            elif 0 <= c < n and 0 <= row < n:
                mark = touched[row, c]
                if mark == 0 or (mark == 1 and held[b]):
                    touched[row, c] = 3 if held[b] else 1
            elif t > clear_from[b]:
                break
            if t_c < t_r:
                t = t_c
                t_c += t_dc
                c += step_c
            else:
                t = t_r
                t_r += t_dr
                row += step_r
    for i in range(n):
        for j in range(n):
            mark = touched[i, j]
            unheld = not math.isfinite(held_hit[i, j]) or stamp - held_hit[i, j] > hold
            if mark == 3 or (mark == 1 and unheld):
                logodds[i, j] = max(logodds[i, j] - miss, -clamp)
            elif mark == 2:
                logodds[i, j] = min(logodds[i, j] + hit, clamp)
                last_hit[i, j] = stamp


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
        max_clear_range: float = 4.5,
        hold_s: float = math.inf,
        release_radius: float = 0.1,
        unseen_hold_s: float = math.inf,
    ) -> None:
        if resolution <= 0 or size_m <= 2 * resolution:
            raise ConfigError(f"obstacle layer: bad geometry (resolution {resolution}, size {size_m})")
        if not 0 < threshold <= clamp:
            raise ConfigError(f"obstacle layer: threshold {threshold} must lie in (0, clamp={clamp}]")
        if hold_s < 0:
            raise ConfigError(f"obstacle layer: hold_s must not be negative (got {hold_s})")
        self.resolution = resolution
        self.cells = math.ceil(size_m / resolution)
        self.hit, self.miss, self.clamp, self.threshold = hit, miss, clamp, threshold
        self.persistence_s = persistence_s
        self.max_clear_range = max_clear_range
        self.hold_s = hold_s
        self.release_radius = release_radius
        self.unseen_hold_s = unseen_hold_s
        self.logodds = np.zeros((self.cells, self.cells), dtype=np.float32)
        self.last_hit = np.full((self.cells, self.cells), -np.inf)
        self.held_hit = np.full((self.cells, self.cells), -np.inf)  # last hit by a held beam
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
        held = np.full_like(self.held_hit, -np.inf)
        n = self.cells
        src_c = slice(max(0, shift[0]), min(n, n + shift[0]))
        dst_c = slice(max(0, -shift[0]), min(n, n - shift[0]))
        src_r = slice(max(0, shift[1]), min(n, n + shift[1]))
        dst_r = slice(max(0, -shift[1]), min(n, n - shift[1]))
        if src_c.start < src_c.stop and src_r.start < src_r.stop:
            fresh[dst_r, dst_c] = self.logodds[src_r, src_c]
            stamps[dst_r, dst_c] = self.last_hit[src_r, src_c]
            held[dst_r, dst_c] = self.held_hit[src_r, src_c]
        self.logodds, self.last_hit, self.held_hit, self.origin = fresh, stamps, held, want

    # ------------------------------------------------------------------ update

    def update(
        self, sensor_pose: Pose2D, scan: LaserScan, stamp: float | None = None, *, held: np.ndarray | None = None,
        held_origin: tuple[float, float] | None = None, held_blind: float = 0.0,
        see_through: np.ndarray | None = None, held_fov: float | None = None,
    ) -> None:
        """Fuse one scan seen from ``sensor_pose`` (the sensor's pose in the map frame).

        ``held``: per beam, True for returns of a sensor that sees what the LIDAR plane misses (the
        depth slots of a fused scan); see the module docstring. ``held_origin``: where, in the scan's
        frame, that sensor sits (the camera): held beams are traced from there to their returns, and
        clear cells only farther than ``held_blind`` from it along the camera's axis (the scan's
        heading). ``see_through``: per beam, the camera's own range on the same bearings (nan where it
        saw nothing), traced like held beams wherever the scan's slot is not held, clearing but not
        marking."""
        self.stamp = float(scan.header.stamp if stamp is None else stamp)
        self.recentre(sensor_pose.x, sensor_pose.y)
        res = self.resolution
        raw = scan.ranges.astype(np.float64)
        valid = scan.valid_mask
        # REP 117: +inf (or beyond range_max) is "no return: free as far as the sensor sees"; nan is invalid
        with np.errstate(invalid="ignore"):
            open_beam = (np.isposinf(raw) | (np.isfinite(raw) & (raw > scan.range_max)))
        use = valid | open_beam
        beam_angles = scan.angles[use]
        ranges = np.where(valid[use], raw[use], np.inf)
        if held is None:
            held_beams = np.zeros(len(ranges), dtype=np.bool_)
        else:
            held = np.asarray(held, dtype=np.bool_)
            if held.shape != raw.shape:
                raise ConfigError(f"obstacle layer: held mask has {held.shape} entries for {raw.shape} beams")
            held_beams = np.ascontiguousarray(held[use] & valid[use])
        marks = np.ones(len(ranges), dtype=np.bool_)
        if see_through is not None and held_origin is not None:
            extra = np.asarray(see_through, dtype=np.float64)
            if extra.shape != raw.shape:
                raise ConfigError(
                    f"obstacle layer: see_through has {extra.shape} entries for {raw.shape} beams"
                )
            taken = np.zeros(raw.shape, dtype=np.bool_)
            if held is not None:
                taken = held & valid
            with np.errstate(invalid="ignore"):
                extra_use = (np.isfinite(extra) & (extra > 0) | np.isposinf(extra)) & ~taken
            beam_angles = np.concatenate((beam_angles, scan.angles[extra_use]))
            ranges = np.concatenate((ranges, extra[extra_use]))
            held_beams = np.concatenate((held_beams, np.ones(int(extra_use.sum()), dtype=np.bool_)))
            marks = np.concatenate((marks, np.zeros(int(extra_use.sum()), dtype=np.bool_)))
        angles = beam_angles + sensor_pose.yaw
        cos, sin = np.cos(angles), np.sin(angles)
        ox = np.full(len(ranges), sensor_pose.x)
        oy = np.full(len(ranges), sensor_pose.y)
        clear_from = np.zeros(len(ranges))
        if held_origin is not None and held_beams.any():
            # the held returns as points, re-aimed from the camera: the LIDAR-frame ray from the robot's
            # centre crosses cells the camera's line of sight does not (a thin arm's, on the way past it)
            c0, s0 = math.cos(sensor_pose.yaw), math.sin(sensor_pose.yaw)
            cx = sensor_pose.x + c0 * held_origin[0] - s0 * held_origin[1]
            cy = sensor_pose.y + s0 * held_origin[0] + c0 * held_origin[1]
            endless = np.nonzero(held_beams & np.isposinf(ranges))[0]  # seen free along the bearing: same direction
            ox[endless], oy[endless] = cx, cy
            k = np.nonzero(held_beams & np.isfinite(ranges))[0]
            hx, hy = ox[k] + cos[k] * ranges[k], oy[k] + sin[k] * ranges[k]
            length = np.hypot(hx - cx, hy - cy)
            ok = length > 1e-6
            k = k[ok]
            ox[k], oy[k] = cx, cy
            cos[k], sin[k] = (hx[ok] - cx) / length[ok], (hy[ok] - cy) / length[ok]
            ranges = ranges.copy()
            ranges[k] = length[ok]
            k = np.concatenate((k, endless))
            if held_blind > 0:
                # depth is measured along the camera's axis: a ray at angle a off it reaches depth d at d / cos a
                axial = np.maximum(cos[k] * c0 + sin[k] * s0, 0.05)
                clear_from[k] = held_blind / axial
        _trace_scan(
            self.logodds, self.last_hit, self.held_hit, ox / res - self.origin[0], oy / res - self.origin[1],
            cos, sin, ranges / res, held_beams, clear_from / res, marks, self.max_clear_range / res, self.hit,
            self.miss, self.clamp, self.stamp, self.hold_s,
        )
        self._release_beside_lidar(ox, oy, cos, sin, ranges, held_beams, marks)
        if held_origin is not None and held_fov is not None:
            self._drop_out_of_view(sensor_pose, held_origin, held_fov)

    def _drop_out_of_view(self, sensor_pose: Pose2D, origin: tuple[float, float], fov: float) -> None:
        """Held cells outside the camera's horizontal field of view (half angle ``fov``: beside or behind
        the robot, where it cannot look) are dropped ``unseen_hold_s`` after their last hit, and the
        LIDAR clears them from then on; in the field of view (also inside the blind range, where a cable
        the robot stopped before lies) they stay until seen free."""
        if not math.isfinite(self.unseen_hold_s):
            return
        old = np.isfinite(self.held_hit) & (self.stamp - self.held_hit > self.unseen_hold_s)
        if not old.any():
            return
        rows, cols = np.nonzero(old)
        c0, s0 = math.cos(sensor_pose.yaw), math.sin(sensor_pose.yaw)
        cx = sensor_pose.x + c0 * origin[0] - s0 * origin[1]
        cy = sensor_pose.y + s0 * origin[0] + c0 * origin[1]
        res = self.resolution
        dx = (cols + self.origin[0] + 0.5) * res - cx
        dy = (rows + self.origin[1] + 0.5) * res - cy
        bearing = np.abs(np.arctan2(-s0 * dx + c0 * dy, c0 * dx + s0 * dy))
        out = bearing > fov
        self.held_hit[rows[out], cols[out]] = -np.inf

    def _release_beside_lidar(
        self, ox: np.ndarray, oy: np.ndarray, cos: np.ndarray, sin: np.ndarray, ranges: np.ndarray,
        held_beams: np.ndarray, marks: np.ndarray,
    ) -> None:
        """Held returns of this scan within ``release_radius`` of one of its LIDAR returns are the edge of
        something the LIDAR sees too (a worker's silhouette, where the camera's slot straddles the body and
        the LIDAR's beam passes beside it): not held, so the LIDAR clears them once it has gone. A held
        cell in front of the camera's blind range could never be seen free again."""
        if self.release_radius <= 0:
            return
        hit = marks & np.isfinite(ranges)
        if not (hit & held_beams).any() or not (hit & ~held_beams).any():
            return
        res, n = self.resolution, self.cells

        def cells(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            c = np.floor((ox[k] + cos[k] * ranges[k]) / res).astype(np.int64) - self.origin[0]
            r = np.floor((oy[k] + sin[k] * ranges[k]) / res).astype(np.int64) - self.origin[1]
            ok = (c >= 0) & (c < n) & (r >= 0) & (r < n)
            return r[ok], c[ok]

        lr, lc = cells(hit & ~held_beams)
        hr, hc = cells(hit & held_beams)
        from scipy.ndimage import binary_dilation

        reach = math.ceil(self.release_radius / res)
        yy, xx = np.mgrid[-reach : reach + 1, -reach : reach + 1]
        lidar = np.zeros((n, n), dtype=bool)
        lidar[lr, lc] = True
        near = binary_dilation(lidar, structure=(xx**2 + yy**2) <= reach * reach)
        release = near[hr, hc] & (self.held_hit[hr, hc] == self.stamp)
        self.held_hit[hr[release], hc[release]] = -np.inf

    def clear_footprint(self, pose: Pose2D, half_length: float, half_width: float) -> None:
        """Forget every cell whose centre lies inside the body rectangle at ``pose``: the body is there,
        so nothing else is (a held cell there can never be seen free again, the camera sees nothing so
        near, and would stop the robot for good)."""
        res = self.resolution
        reach = math.hypot(half_length, half_width)
        c0 = max(0, math.floor((pose.x - reach) / res) - self.origin[0])
        c1 = min(self.cells, math.floor((pose.x + reach) / res) - self.origin[0] + 1)
        r0 = max(0, math.floor((pose.y - reach) / res) - self.origin[1])
        r1 = min(self.cells, math.floor((pose.y + reach) / res) - self.origin[1] + 1)
        if c0 >= c1 or r0 >= r1:
            return
        rows, cols = np.mgrid[r0:r1, c0:c1]
        dx = (cols + self.origin[0] + 0.5) * res - pose.x
        dy = (rows + self.origin[1] + 0.5) * res - pose.y
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        inside = (np.abs(c * dx + s * dy) < half_length) & (np.abs(-s * dx + c * dy) < half_width)
        window = (slice(r0, r1), slice(c0, c1))
        self.logodds[window] = np.where(inside, np.minimum(self.logodds[window], 0.0), self.logodds[window])
        self.held_hit[window] = np.where(inside, -np.inf, self.held_hit[window])

    def clear(self) -> None:
        self.logodds[:] = 0.0
        self.last_hit[:] = -np.inf
        self.held_hit[:] = -np.inf

    # ------------------------------------------------------------------ queries

    def occupied_mask(self) -> np.ndarray:
        """Cells above the threshold hit within ``persistence_s`` (held cells: within ``hold_s``)."""
        held = np.isfinite(self.held_hit) & ((self.stamp - self.held_hit) <= self.hold_s)
        fresh = ((self.stamp - self.last_hit) <= self.persistence_s) | held
        return (self.logodds >= self.threshold) & fresh

    def occupied_points(
        self, centre: tuple[float, float] | None = None, radius: float | None = None, *, held_only: bool = False
    ) -> FloatArray:
        """Centres of the occupied cells, in the map frame (optionally within ``radius`` of ``centre``;
        ``held_only``: only the cells a held beam, the depth camera, has hit)."""
        mask = self.occupied_mask()
        if held_only:
            mask &= np.isfinite(self.held_hit)
        rows, cols = np.nonzero(mask)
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
