"""Best-first grid search (A*, Dijkstra, forward A*) compiled with numba.

One kernel serves every search planner: 8-neighbour moves on a boolean obstacle grid, straight
step 1 and diagonal sqrt(2) (times an optional per-cell cost factor), a diagonal only where both
side cells are free (the MovingAI "no corner cutting" rule), an indexed binary heap with
decrease-key keyed by f with ties to the node nearer the goal, and closed nodes
that are never reopened. With the octile heuristic (consistent) that is exact A*; with
``heuristic=ZERO`` it is Dijkstra; ``forward=True`` and ``weighted=True`` give the paper's
forward search (five directions nearest to the goal, F = G + (1 + r_c / R) H).

Each node is closed at most once, so a search stops after at most ``rows * cols`` expansions:
it cannot hang. Work arrays live in a :class:`SearchWorkspace` reused between queries on grids of
the same size; a generation stamp replaces clearing them, so a short query costs only the nodes
it touches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

SQRT2 = math.sqrt(2.0)
ZERO, OCTILE, EUCLIDEAN = 0, 1, 2
#: heap key = g + h (1 + TIE): among equal f the node nearer the goal comes first; the shift
#: (< 1e-9 x h) is far below the gap between distinct octile lengths on any grid we plan on
TIE = 1e-9
HEURISTICS = {"zero": ZERO, "octile": OCTILE, "euclidean": EUCLIDEAN}

# Neighbour k is at angle k * 45 degrees in (row, col) space: (d_row, d_col) = (sin, cos).
DIR_ROW = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
DIR_COL = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)


@dataclass(slots=True)
class SearchOutcome:
    """What one search returns: the cell path (row, col) from start to goal, or an empty array."""

    found: bool
    cells: np.ndarray
    cost: float
    expanded: int


class SearchWorkspace:
    """Reusable per-node arrays for grids of one size (g, parent, heap position, stamps)."""

    def __init__(self, n_cells: int) -> None:
        self.n_cells = n_cells
        self.g = np.zeros(n_cells, dtype=np.float64)
        self.parent = np.zeros(n_cells, dtype=np.int32)
        self.state = np.zeros(n_cells, dtype=np.int32)  # 2 gen: open, 2 gen + 1: closed
        self.hpos = np.zeros(n_cells, dtype=np.int32)
        self.heap_node = np.zeros(n_cells, dtype=np.int32)
        self.heap_f = np.zeros(n_cells, dtype=np.float64)
        self.generation = 0

    def next_generation(self) -> int:
        self.generation += 1
        if self.generation >= 2**30 - 2:
            self.state[:] = 0
            self.generation = 1
        return self.generation


_WORKSPACES: dict[int, SearchWorkspace] = {}


def workspace_for(n_cells: int) -> SearchWorkspace:
    """A workspace for ``n_cells`` nodes, kept for reuse (a few sizes at most)."""
    ws = _WORKSPACES.get(n_cells)
    if ws is None:
        if len(_WORKSPACES) >= 4:
            _WORKSPACES.clear()
        ws = _WORKSPACES[n_cells] = SearchWorkspace(n_cells)
    return ws


@nb.njit(cache=True, inline="always")
def _sift_up(pos, heap_node, heap_f, hpos):  # type: ignore[no-untyped-def]
    node = heap_node[pos]
    f = heap_f[pos]
    while pos > 0:
        up = (pos - 1) >> 1
        if f < heap_f[up]:
            heap_node[pos] = heap_node[up]
            heap_f[pos] = heap_f[up]
            hpos[heap_node[pos]] = pos
            pos = up
        else:
            break
    heap_node[pos] = node
    heap_f[pos] = f
    hpos[node] = pos


@nb.njit(cache=True, inline="always")
def _sift_down(pos, size, heap_node, heap_f, hpos):  # type: ignore[no-untyped-def]
    node = heap_node[pos]
    f = heap_f[pos]
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        right = child + 1
        if right < size and heap_f[right] < heap_f[child]:
            child = right
        if heap_f[child] < f:
            heap_node[pos] = heap_node[child]
            heap_f[pos] = heap_f[child]
            hpos[heap_node[pos]] = pos
            pos = child
        else:
            break
    heap_node[pos] = node
    heap_f[pos] = f
    hpos[node] = pos


@nb.njit(cache=True, inline="always")
def _heuristic(kind: int, r: int, c: int, gr: int, gc: int) -> float:
    if kind == 0:
        return 0.0
    dr = abs(r - gr)
    dc = abs(c - gc)
    if kind == 1:
        lo = min(dr, dc)
        return float(dr + dc) + (SQRT2 - 2.0) * lo
    return math.sqrt(float(dr * dr + dc * dc))


@nb.njit(cache=True)
def _trace(parent, goal, cols):  # type: ignore[no-untyped-def]
    n = 0
    v = goal
    while v != -1:
        n += 1
        v = parent[v]
    out = np.empty((n, 2), dtype=np.int64)
    v = goal
    i = n - 1
    while v != -1:
        out[i, 0] = v // cols
        out[i, 1] = v % cols
        i -= 1
        v = parent[v]
    return out


@nb.njit(cache=True)
def _search_kernel(  # type: ignore[no-untyped-def]
    blocked,  # uint8[rows * cols], 1 = obstacle
    factor,  # float64[rows * cols] step-cost multiplier of the target cell, or empty
    rows,
    cols,
    start,
    goal,
    heuristic,
    weighted,
    forward,
    dir_row,
    dir_col,
    g,
    parent,
    state,
    hpos,
    heap_node,
    heap_f,
    gen,
):
    use_factor = factor.shape[0] > 0
    sr = start // cols
    sc = start % cols
    gr = goal // cols
    gc = goal % cols
    big_r = math.sqrt(float((sr - gr) ** 2 + (sc - gc) ** 2))
    if big_r <= 0.0:
        big_r = 1.0
    open_mark = 2 * gen
    closed_mark = 2 * gen + 1
    g[start] = 0.0
    parent[start] = -1
    state[start] = open_mark
    h0 = _heuristic(heuristic, sr, sc, gr, gc)
    if weighted:
        h0 *= 2.0
    heap_node[0] = start
    heap_f[0] = h0 * (1.0 + TIE)
    hpos[start] = 0
    size = 1
    expanded = 0
    ok = np.ones(8, dtype=np.bool_)
    offsets = dir_row * cols + dir_col
    while size > 0:
        u = heap_node[0]
        size -= 1
        if size > 0:
            heap_node[0] = heap_node[size]
            heap_f[0] = heap_f[size]
            hpos[heap_node[0]] = 0
            _sift_down(0, size, heap_node, heap_f, hpos)
        state[u] = closed_mark
        expanded += 1
        if u == goal:
            return _trace(parent, goal, cols), g[u], expanded
        ur = u // cols
        uc = u - ur * cols
        gu = g[u]
        # which of the 8 moves are open: straight ones need the target free, diagonal ones the
        # target and both side cells (no corner cutting); outside the grid counts as blocked
        b_e = uc + 1 >= cols or blocked[u + 1] != 0
        b_w = uc == 0 or blocked[u - 1] != 0
        b_s = ur + 1 >= rows or blocked[u + cols] != 0
        b_n = ur == 0 or blocked[u - cols] != 0
        ok[0] = not b_e
        ok[2] = not b_s
        ok[4] = not b_w
        ok[6] = not b_n
        ok[1] = not (b_e or b_s or blocked[u + cols + 1] != 0)
        ok[3] = not (b_s or b_w or blocked[u + cols - 1] != 0)
        ok[5] = not (b_n or b_w or blocked[u - cols - 1] != 0)
        ok[7] = not (b_n or b_e or blocked[u - cols + 1] != 0)
        if forward:
            theta = math.atan2(float(gr - ur), float(gc - uc))
            d0 = math.floor(theta / (math.pi / 4.0) + 0.5) % 8
            for k in range(8):
                dist = (k - d0) % 8
                if dist > 2 and dist < 6:
                    ok[k] = False
        for k in range(8):
            if not ok[k]:
                continue
            vr = ur + dir_row[k]
            vc = uc + dir_col[k]
            v = u + offsets[k]
            diagonal = (k & 1) == 1
            sv = state[v]
            if sv == closed_mark:
                continue
            step = SQRT2 if diagonal else 1.0
            if use_factor:
                step *= factor[v]
            ng = gu + step
            if sv == open_mark:
                if ng >= g[v] - 1e-12:
                    continue
                g[v] = ng
                parent[v] = u
                h = _heuristic(heuristic, vr, vc, gr, gc)
                if weighted:
                    h *= 1.0 + math.sqrt(float((vr - gr) ** 2 + (vc - gc) ** 2)) / big_r
                pos = hpos[v]
                heap_f[pos] = ng + h * (1.0 + TIE)
                _sift_up(pos, heap_node, heap_f, hpos)
            else:
                state[v] = open_mark
                g[v] = ng
                parent[v] = u
                h = _heuristic(heuristic, vr, vc, gr, gc)
                if weighted:
                    h *= 1.0 + math.sqrt(float((vr - gr) ** 2 + (vc - gc) ** 2)) / big_r
                heap_node[size] = v
                heap_f[size] = ng + h * (1.0 + TIE)
                hpos[v] = size
                size += 1
                _sift_up(size - 1, heap_node, heap_f, hpos)
    return np.zeros((0, 2), dtype=np.int64), math.inf, expanded


_EMPTY_FACTOR = np.zeros(0, dtype=np.float64)


def grid_search(
    blocked: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    heuristic: str = "octile",
    weighted: bool = False,
    forward: bool = False,
    factor: np.ndarray | None = None,
) -> SearchOutcome:
    """Search ``blocked`` (bool or uint8, rows x cols) from ``start`` to ``goal`` (row, col cells).

    The caller checks that start and goal are inside the grid and free. ``factor`` (same shape,
    >= 1) multiplies the cost of every step into a cell (a costmap's cost term).
    """
    rows, cols = blocked.shape
    blocked = np.ascontiguousarray(blocked)
    flat = (blocked.view(np.uint8) if blocked.dtype == np.bool_ else blocked.astype(np.uint8)).reshape(-1)
    fac = _EMPTY_FACTOR if factor is None else np.ascontiguousarray(factor, dtype=np.float64).reshape(-1)
    ws = workspace_for(rows * cols)
    gen = ws.next_generation()
    s = int(start[0]) * cols + int(start[1])
    t = int(goal[0]) * cols + int(goal[1])
    cells, cost, expanded = _search_kernel(
        flat, fac, rows, cols, s, t, HEURISTICS[heuristic], weighted, forward, DIR_ROW, DIR_COL,
        ws.g, ws.parent, ws.state, ws.hpos, ws.heap_node, ws.heap_f, gen,
    )
    return SearchOutcome(len(cells) > 0, cells, float(cost), int(expanded))
