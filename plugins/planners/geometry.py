"""Exact segment/grid geometry for paths whose vertices are cell centres, and per-path statistics.

A segment between two cell centres is walked exactly in integer arithmetic (no sampling): it
*crosses* the cells its interior enters, and where it passes exactly through a grid vertex it
*touches the corner* of the two side cells there. A segment is *legal* when every crossed cell
and every corner-touched cell is free: a grid diagonal is then exactly the MovingAI "no corner
cutting" move. A **corner cut** is a segment that touches an occupied cell's corner without
entering it; a **collision** is a segment that enters an occupied cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

FREE, CORNER, COLLISION = 0, 1, 2


@nb.njit(cache=True)
def segment_status(blocked, r0, c0, r1, c1):  # type: ignore[no-untyped-def]
    """0 legal, 1 touches an occupied cell's corner (only), 2 enters an occupied cell."""
    nx = abs(c1 - c0)
    ny = abs(r1 - r0)
    sx = 1 if c1 > c0 else -1
    sy = 1 if r1 > r0 else -1
    x = c0
    y = r0
    ix = 0
    iy = 0
    status = 0
    if blocked[y, x]:
        return 2
    while ix < nx or iy < ny:
        if ix >= nx:
            y += sy
            iy += 1
        elif iy >= ny:
            x += sx
            ix += 1
        else:
            a = (2 * ix + 1) * ny
            b = (2 * iy + 1) * nx
            if a < b:
                x += sx
                ix += 1
            elif b < a:
                y += sy
                iy += 1
            else:
                if blocked[y, x + sx] or blocked[y + sy, x]:
                    status = 1
                x += sx
                y += sy
                ix += 1
                iy += 1
        if blocked[y, x]:
            return 2
    return status


@nb.njit(cache=True)
def segment_cells(r0, c0, r1, c1):  # type: ignore[no-untyped-def]
    """The cells a segment crosses, in order: an 8-connected chain (diagonal steps at vertices)."""
    nx = abs(c1 - c0)
    ny = abs(r1 - r0)
    sx = 1 if c1 > c0 else -1
    sy = 1 if r1 > r0 else -1
    out = np.empty((nx + ny + 1, 2), dtype=np.int64)
    x = c0
    y = r0
    ix = 0
    iy = 0
    n = 0
    out[0, 0] = y
    out[0, 1] = x
    n = 1
    while ix < nx or iy < ny:
        if ix >= nx:
            y += sy
            iy += 1
        elif iy >= ny:
            x += sx
            ix += 1
        else:
            a = (2 * ix + 1) * ny
            b = (2 * iy + 1) * nx
            if a < b:
                x += sx
                ix += 1
            elif b < a:
                y += sy
                iy += 1
            else:
                x += sx
                y += sy
                ix += 1
                iy += 1
        out[n, 0] = y
        out[n, 1] = x
        n += 1
    return out[:n]


@nb.njit(cache=True)
def _path_counts(blocked, pts):  # type: ignore[no-untyped-def]
    corner = 0
    collide = 0
    for i in range(pts.shape[0] - 1):
        s = segment_status(blocked, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1])
        if s == 1:
            corner += 1
        elif s == 2:
            collide += 1
    return corner, collide


@nb.njit(cache=True)
def _dense(pts):  # type: ignore[no-untyped-def]
    total = 1
    for i in range(pts.shape[0] - 1):
        total += abs(pts[i + 1, 0] - pts[i, 0]) + abs(pts[i + 1, 1] - pts[i, 1])
    out = np.empty((total, 2), dtype=np.int64)
    out[0] = pts[0]
    n = 1
    for i in range(pts.shape[0] - 1):
        seg = segment_cells(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1])
        for j in range(1, seg.shape[0]):
            out[n] = seg[j]
            n += 1
    return out[:n].copy()


def dense_cells(waypoints: np.ndarray) -> np.ndarray:
    """The 8-connected cell chain through every segment of a waypoint path (no repeated joints)."""
    if len(waypoints) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return _dense(np.ascontiguousarray(waypoints, dtype=np.int64))


def inflection_count(waypoints: np.ndarray) -> int:
    """Interior vertices where the heading changes (collinear vertices and repeats do not count)."""
    pts = np.asarray(waypoints, dtype=np.int64)
    if len(pts) < 3:
        return 0
    d = np.diff(pts, axis=0)
    d = d[np.any(d != 0, axis=1)]
    if len(d) < 2:
        return 0
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = (d[:-1] * d[1:]).sum(axis=1)
    return int(np.count_nonzero((cross != 0) | (dot < 0)))


def path_length(waypoints: np.ndarray) -> float:
    """Euclidean length in cells."""
    if len(waypoints) < 2:
        return 0.0
    return float(np.hypot(*np.diff(waypoints.astype(np.float64), axis=0).T).sum())


def compress_collinear(cells: np.ndarray) -> np.ndarray:
    """Drop interior vertices that continue the previous heading (geometry unchanged)."""
    pts = np.asarray(cells, dtype=np.int64)
    if len(pts) < 3:
        return pts.copy()
    d = np.diff(pts, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    keep = np.concatenate([[True], turn, [True]])
    return pts[keep]


@dataclass(slots=True)
class PathStats:
    length_cells: float
    inflections: int
    corner_cuts: int
    collisions: int
    min_clearance_cells: float


def clearance_field(occupied: np.ndarray) -> np.ndarray:
    """Per cell: distance (cells) from its centre to the nearest occupied cell's centre (Nav2's measure).

    0 for occupied cells; ``inf`` everywhere when nothing is occupied.
    """
    if not occupied.any():
        return np.full(occupied.shape, np.inf)
    from scipy.ndimage import distance_transform_edt

    return np.asarray(distance_transform_edt(~occupied), dtype=np.float64)


def path_stats(waypoints: np.ndarray, blocked: np.ndarray, clearance: np.ndarray | None = None) -> PathStats:
    """Length, inflections, corner cuts and collisions against ``blocked``; clearance from ``clearance``."""
    pts = np.ascontiguousarray(waypoints, dtype=np.int64)
    corner, collide = _path_counts(np.ascontiguousarray(blocked, dtype=np.bool_), pts) if len(pts) > 1 else (0, 0)
    if clearance is None:
        clearance = clearance_field(np.asarray(blocked, dtype=bool))
    chain = dense_cells(pts)
    min_clear = float(clearance[chain[:, 0], chain[:, 1]].min()) if len(chain) else math.nan
    return PathStats(path_length(pts), inflection_count(pts), int(corner), int(collide), min_clear)
