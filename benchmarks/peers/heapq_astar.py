"""Our A* (octile, no corner cutting, ties to the larger g) in plain Python with heapq: the
"before numba" point of the benchmark. Same expansions as the numba kernel up to tie order."""

from __future__ import annotations

import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)
MOVES = [(0, 1, 1.0), (1, 1, SQRT2), (1, 0, 1.0), (1, -1, SQRT2), (0, -1, 1.0), (-1, -1, SQRT2), (-1, 0, 1.0), (-1, 1, SQRT2)]


def heapq_astar(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[float, int]:
    """Optimal octile cost from start to goal (row, col) and the expansions; inf when unreachable."""
    rows, cols = blocked.shape
    grid = blocked.tolist()
    gr, gc = goal

    def h(r: int, c: int) -> float:
        dr, dc = abs(r - gr), abs(c - gc)
        return dr + dc + (SQRT2 - 2.0) * min(dr, dc)

    g = {start: 0.0}
    closed: set[tuple[int, int]] = set()
    heap = [(h(*start), h(*start), start)]
    expanded = 0
    while heap:
        _, _, u = heapq.heappop(heap)
        if u in closed:
            continue
        closed.add(u)
        expanded += 1
        if u == goal:
            return g[u], expanded
        ur, uc = u
        gu = g[u]
        for dr, dc, step in MOVES:
            vr, vc = ur + dr, uc + dc
            if not (0 <= vr < rows and 0 <= vc < cols) or grid[vr][vc]:
                continue
            if dr and dc and (grid[ur][vc] or grid[vr][uc]):
                continue
            v = (vr, vc)
            if v in closed:
                continue
            ng = gu + step
            if ng < g.get(v, math.inf):
                g[v] = ng
                hv = h(vr, vc)
                heapq.heappush(heap, (ng + hv, hv, v))
    return math.inf, expanded
