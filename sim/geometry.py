"""Trench geometry compiled from a :class:`~trenchbot.sim.world.World`: channels, floor, rasters.

- :class:`Channel`: a centre line sampled every ``ds`` metres (points, tangents, left normals,
  arc lengths) and the floor height field ``heights[i, j]`` over (arc length ``s_i``, lateral
  offset ``d_j``). Channel 0 is the main trench; each junction adds a branch.
- :class:`TerrainRaster`: the same floor and trench outline resampled on a world x/y grid
  (row = y, col = x) for fast look-ups by the robot physics and the ground-truth map:
  floor height, signed clearance to the nearest wall (m, positive inside), track slip,
  water depth, and arc length along the trench.

Everything random here (roughness) is drawn from a generator seeded by the world's seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree
from trenchbot.core.messages import FloatArray
from trenchbot.sim.world import BendSection, StraightSection, World

DS = 0.05  # centre-line sampling, m
DD = 0.05  # lateral sampling of the floor height field, m


@dataclass
class Channel:
    index: int
    width: float
    length: float
    s: FloatArray  # (n,)
    points: FloatArray  # (n, 2)
    tangents: FloatArray  # (n, 2)
    normals: FloatArray  # (n, 2), left of the tangent
    base: FloatArray  # (n,) floor level from slopes and steps, no roughness
    d: FloatArray  # (m,) lateral sample offsets, -w/2 .. w/2
    heights: FloatArray  # (n, m) floor height
    slip: FloatArray  # (n,) track slip fraction
    water_surface: FloatArray  # (n,) water surface height, -inf where dry
    s_offset: float = 0.0  # arc length of this channel's start, measured along the main trench
    open_start: bool = False  # a branch opens into the main trench at s = 0

    @property
    def half_width(self) -> float:
        return self.width / 2

    def frame_at(self, s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Point, tangent and left normal at arc length ``s`` (clamped to the channel)."""
        i = int(np.clip(round(s / DS), 0, self.s.size - 1))
        ds = s - self.s[i]
        return self.points[i] + ds * self.tangents[i], self.tangents[i], self.normals[i]

    def to_world(self, s: float, offset: float) -> tuple[float, float]:
        p, _, n = self.frame_at(s)
        q = p + offset * n
        return float(q[0]), float(q[1])

    def heading(self, s: float) -> float:
        _, t, _ = self.frame_at(s)
        return math.atan2(t[1], t[0])

    def floor_at(self, s: float, offset: float) -> float:
        return float(bilinear(self.heights, s / DS, (offset + self.half_width) / DD))

    def base_at(self, s: float) -> float:
        return float(np.interp(s, self.s, self.base))


def bilinear(grid: FloatArray, fi: float | FloatArray, fj: float | FloatArray) -> FloatArray:
    """Bilinear interpolation of ``grid`` at fractional indices (clamped at the edges)."""
    fi = np.clip(np.asarray(fi, dtype=np.float64), 0, grid.shape[0] - 1)
    fj = np.clip(np.asarray(fj, dtype=np.float64), 0, grid.shape[1] - 1)
    i0 = np.minimum(np.floor(fi).astype(np.int64), grid.shape[0] - 2) if grid.shape[0] > 1 else np.zeros_like(fi, int)
    j0 = np.minimum(np.floor(fj).astype(np.int64), grid.shape[1] - 2) if grid.shape[1] > 1 else np.zeros_like(fj, int)
    ti = fi - i0
    tj = fj - j0
    i1 = np.minimum(i0 + 1, grid.shape[0] - 1)
    j1 = np.minimum(j0 + 1, grid.shape[1] - 1)
    return (
        grid[i0, j0] * (1 - ti) * (1 - tj)
        + grid[i1, j0] * ti * (1 - tj)
        + grid[i0, j1] * (1 - ti) * tj
        + grid[i1, j1] * ti * tj
    )


# --------------------------------------------------------------------------- centre lines


def _main_centre_line(world: World) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points and headings of the main centre line every DS metres, from the sections."""
    xs, ys, yaws = [0.0], [0.0], [0.0]
    x = y = yaw = 0.0
    for sec in world.trench.sections:
        if isinstance(sec, StraightSection):
            n = max(1, round(sec.length / DS))
            step = sec.length / n
            for _ in range(n):
                x += step * math.cos(yaw)
                y += step * math.sin(yaw)
                xs.append(x)
                ys.append(y)
                yaws.append(yaw)
        elif isinstance(sec, BendSection):
            angle = math.radians(sec.angle_deg)
            arc = abs(angle) * sec.radius
            n = max(1, round(arc / DS))
            dyaw = angle / n
            chord = 2 * sec.radius * math.sin(abs(dyaw) / 2)
            for _ in range(n):
                mid = yaw + dyaw / 2
                x += chord * math.cos(mid)
                y += chord * math.sin(mid)
                yaw += dyaw
                xs.append(x)
                ys.append(y)
                yaws.append(yaw)
    return np.array(xs), np.array(ys), np.array(yaws)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma_cells: float) -> FloatArray:
    """Unit-variance Gaussian random field with correlation ``sigma_cells`` (in samples)."""
    field = rng.standard_normal(shape)
    if sigma_cells > 0.5:
        field = ndimage.gaussian_filter(field, sigma=sigma_cells, mode="reflect")
    std = float(field.std())
    return field / std if std > 0 else field


def _taper(s: FloatArray, start: float, end: float, ramp: float = 0.3) -> FloatArray:
    """1 inside [start, end], 0 outside, with cosine ramps of ``ramp`` m."""
    up = np.clip((s - start) / ramp + 0.5, 0, 1)
    down = np.clip((end - s) / ramp + 0.5, 0, 1)
    w = np.minimum(up, down)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def build_channels(world: World) -> list[Channel]:
    """Every channel of the world with its floor height field."""
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, 0x7E4C]))
    xs, ys, yaws = _main_centre_line(world)
    main_len = world.main_length
    s = np.linspace(0.0, main_len, xs.size)
    specs: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, float, float, bool]] = [
        (s, np.column_stack((xs, ys)), np.cos(yaws), np.sin(yaws), world.trench.width, main_len, 0.0, False)
    ]
    for junction in world.trench.junctions:
        i = round(junction.at / DS)
        i = min(max(i, 0), xs.size - 1)
        sign = 1.0 if junction.side == "left" else -1.0
        yaw = yaws[i] + sign * math.pi / 2
        half_main = world.trench.width / 2
        ox = xs[i] - math.sin(yaws[i]) * half_main * sign
        oy = ys[i] + math.cos(yaws[i]) * half_main * sign
        n = max(1, round(junction.length / DS))
        sb = np.linspace(0.0, junction.length, n + 1)
        pts = np.column_stack((ox + sb * math.cos(yaw), oy + sb * math.sin(yaw)))
        specs.append(
            (sb, pts, np.full(sb.size, math.cos(yaw)), np.full(sb.size, math.sin(yaw)), junction.width,
             junction.length, junction.at, True)
        )

    channels: list[Channel] = []
    for index, (cs, pts, tx, ty, width, length, s_offset, open_start) in enumerate(specs):
        tangents = np.column_stack((tx, ty))
        normals = np.column_stack((-ty, tx))
        base = np.zeros(cs.size)
        if index > 0:
            base += channels[0].base_at(s_offset)
        for slope in world.floor.slopes:
            if slope.channel == index:
                rise = math.tan(math.radians(slope.angle_deg))
                base += np.clip(cs - slope.at, 0.0, slope.length) * rise
        for step in world.floor.steps:
            if step.channel == index:
                base += np.where(cs >= step.at, step.height, 0.0)
        m = max(2, round(width / DD) + 1)
        d = np.linspace(-width / 2, width / 2, m)
        rough = world.floor.roughness
        noise = _smooth_noise(rng, (cs.size, m), rough.correlation / DS / 2)
        heights = base[:, None] + rough.amplitude * noise
        slip = np.zeros(cs.size)
        sand_noise = _smooth_noise(rng, (cs.size, m), 0.08 / DS)
        for patch in world.floor.sand:
            if patch.channel == index:
                w = _taper(cs, patch.start, patch.end)
                heights += patch.roughness * w[:, None] * sand_noise
                slip = np.maximum(slip, patch.slip * w)
        ss, dd = np.meshgrid(cs, d, indexing="ij")
        # each pit / bump only touches the rows within its radius (the cosine profile is 0 beyond it)
        for pit in world.floor.pits:
            if pit.channel == index:
                rows = slice(*np.searchsorted(cs, [pit.at - pit.radius, pit.at + pit.radius], side="right"))
                r = np.hypot(ss[rows] - pit.at, dd[rows] - pit.offset)
                heights[rows] -= np.where(r < pit.radius, pit.depth * 0.5 * (1 + np.cos(np.pi * r / pit.radius)), 0.0)
        for bump in world.floor.bumps:
            if bump.channel == index:
                rows = slice(*np.searchsorted(cs, [bump.at - bump.radius, bump.at + bump.radius], side="right"))
                r = np.hypot(ss[rows] - bump.at, dd[rows] - bump.offset)
                heights[rows] += np.where(r < bump.radius, bump.height * 0.5 * (1 + np.cos(np.pi * r / bump.radius)), 0.0)
        water = np.full(cs.size, -np.inf)
        for pool in world.water:
            if pool.channel == index:
                inside = (cs >= pool.start) & (cs <= pool.end)
                if inside.any():
                    level = float(heights[inside].min()) + pool.depth
                    water[inside] = np.maximum(water[inside], level)
        channels.append(
            Channel(index, width, length, cs, pts, tangents, normals, base, d, heights, slip, water, s_offset, open_start)
        )
    return channels


# --------------------------------------------------------------------------- world raster


@dataclass
class TerrainRaster:
    """World-aligned rasters (row = y, col = x) of the trench, for look-ups by position."""

    resolution: float
    origin: tuple[float, float]  # world x, y of cell (0, 0)'s centre
    height: FloatArray  # floor height (m); nan outside the trench
    clearance: FloatArray  # signed distance to the nearest wall (m), positive inside
    slip: FloatArray
    water: FloatArray  # water depth (m)
    along: FloatArray  # arc length along the trench (branches: main position + branch s), nan outside
    channel: np.ndarray  # int8 channel index, -1 outside

    def fractional(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return (np.asarray(y) - self.origin[1]) / self.resolution, (np.asarray(x) - self.origin[0]) / self.resolution

    def sample(self, layer: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        fi, fj = self.fractional(x, y)
        return bilinear(layer, fi, fj)

    def floor(self, x: FloatArray, y: FloatArray) -> FloatArray:
        return self.sample(self.height_filled, x, y)

    @property
    def height_filled(self) -> FloatArray:
        return self._filled

    def __post_init__(self) -> None:
        filled = self.height.copy()
        bad = ~np.isfinite(filled)
        if bad.any() and (~bad).any():
            # outside the trench: the height of the nearest floor cell (walls are handled by clearance)
            idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
            filled = filled[tuple(idx)]
        self._filled = np.ascontiguousarray(np.nan_to_num(filled, nan=0.0))
        self.along_filled = np.ascontiguousarray(np.nan_to_num(self.along, nan=0.0))


def build_raster(world: World, channels: list[Channel], resolution: float = 0.05) -> TerrainRaster:
    """Resample the channels on a world grid covering the trench plus a wall margin."""
    margin = 0.5
    all_pts = np.vstack([c.points for c in channels])
    half = max(c.half_width for c in channels)
    lo = all_pts.min(axis=0) - half - margin
    hi = all_pts.max(axis=0) + half + margin
    while ((hi - lo) / resolution).prod() > 12e6:
        resolution *= 1.5
    ncols = math.ceil((hi[0] - lo[0]) / resolution) + 1
    nrows = math.ceil((hi[1] - lo[1]) / resolution) + 1
    gx = lo[0] + np.arange(ncols) * resolution
    gy = lo[1] + np.arange(nrows) * resolution
    shape = (nrows, ncols)
    height = np.full(shape, np.nan)
    clearance = np.full(shape, -np.inf)
    slip = np.zeros(shape)
    water = np.zeros(shape)
    along = np.full(shape, np.nan)
    chan = np.full(shape, -1, dtype=np.int8)
    end_walls = world.trench.end_walls
    for c in channels:
        tree = cKDTree(c.points)
        cmin = c.points.min(axis=0) - c.half_width - margin
        cmax = c.points.max(axis=0) + c.half_width + margin
        cols = np.nonzero((gx >= cmin[0]) & (gx <= cmax[0]))[0]
        rows = np.nonzero((gy >= cmin[1]) & (gy <= cmax[1]))[0]
        if cols.size == 0 or rows.size == 0:
            continue
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        px, py = gx[cc].ravel(), gy[rr].ravel()
        dist, nearest = tree.query(np.column_stack((px, py)), distance_upper_bound=c.half_width + margin + DS)
        ok = np.isfinite(dist)
        if not ok.any():
            continue
        px, py, nearest = px[ok], py[ok], nearest[ok]
        rr_ok, cc_ok = rr.ravel()[ok], cc.ravel()[ok]
        rel_x = px - c.points[nearest, 0]
        rel_y = py - c.points[nearest, 1]
        s = c.s[nearest] + rel_x * c.tangents[nearest, 0] + rel_y * c.tangents[nearest, 1]
        d = rel_x * c.normals[nearest, 0] + rel_y * c.normals[nearest, 1]
        lateral = c.half_width - np.abs(d)
        start_clear = (s + 1.0) if c.open_start else (s if end_walls else s + 1.0)
        end_clear = (c.length - s) if end_walls else (c.length - s + 1.0)
        clear = np.minimum(lateral, np.minimum(start_clear, end_clear))
        if c.open_start:
            clear = np.where(s < -DS, -np.inf, clear)
        better = clear > clearance[rr_ok, cc_ok]
        inside = clear >= -1e-9
        take = better & (inside | (chan[rr_ok, cc_ok] < 0))
        r_t, c_t = rr_ok[take], cc_ok[take]
        clearance[r_t, c_t] = clear[take]
        fi = np.clip(s[take], 0, c.length) / DS
        fj = (np.clip(d[take], -c.half_width, c.half_width) + c.half_width) / DD
        height[r_t, c_t] = bilinear(c.heights, fi, fj)
        slip[r_t, c_t] = np.interp(s[take], c.s, c.slip)
        surface = np.interp(s[take], c.s, c.water_surface, left=-np.inf, right=-np.inf)
        water[r_t, c_t] = np.maximum(0.0, surface - height[r_t, c_t])
        along[r_t, c_t] = c.s_offset + s[take] if c.index > 0 else s[take]
        chan[r_t, c_t] = np.where(clear[take] >= 0, c.index, -1)
    clearance[~np.isfinite(clearance)] = -margin
    outside = chan < 0
    slip[outside] = 0.0
    water[outside] = 0.0
    height[outside] = np.nan
    along[outside] = np.nan
    return TerrainRaster(
        resolution=resolution,
        origin=(float(lo[0]), float(lo[1])),
        height=height,
        clearance=clearance,
        slip=slip,
        water=np.nan_to_num(water),
        along=along,
        channel=chan,
    )


# --------------------------------------------------------------------------- fast look-ups (numba)


@numba.njit(cache=True, fastmath=True)
def raster_bilinear(layer: np.ndarray, ox: float, oy: float, res: float, x: float, y: float) -> float:
    fi = (y - oy) / res
    fj = (x - ox) / res
    nr, nc = layer.shape
    if fi < 0.0:
        fi = 0.0
    if fj < 0.0:
        fj = 0.0
    if fi > nr - 1.000001:
        fi = nr - 1.000001
    if fj > nc - 1.000001:
        fj = nc - 1.000001
    i0 = int(fi)
    j0 = int(fj)
    ti = fi - i0
    tj = fj - j0
    return (
        layer[i0, j0] * (1 - ti) * (1 - tj)
        + layer[i0 + 1, j0] * ti * (1 - tj)
        + layer[i0, j0 + 1] * (1 - ti) * tj
        + layer[i0 + 1, j0 + 1] * ti * tj
    )
