"""RRT on the grid (LaValle 1998), seeded: goal bias, fixed step, nodes at cell centres, edges
checked exactly against the obstacle grid. Bounded by ``max_iterations``: never hangs.

Edges are rejected when they enter an occupied cell; with ``strict_corners`` also when they touch
an occupied cell's corner (off by default, as in the classic algorithm: RRT paths may cut corners,
the collision risk the paper reports for it)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numba as nb
import numpy as np
from pydantic import Field
from trenchbot.plugins.planners.base import GridPlanner, GridPlannerConfig, Solution
from trenchbot.plugins.planners.geometry import segment_status


class RRTConfig(GridPlannerConfig):
    step_cells: float = Field(6.0, gt=0, description="steering step, cells")
    goal_bias: float = Field(0.1, ge=0, le=1, description="probability of sampling the goal")
    max_iterations: int = Field(20000, ge=1, le=10_000_000)
    strict_corners: bool = Field(False, description="also reject edges touching an obstacle corner")
    seed: int | None = Field(None, description="seed of this planner's stream; default: the run seed")


@nb.njit(cache=True)
def _rrt(blocked, sr, sc, gr, gc, free_rows, free_cols, coins, picks, step, goal_bias, strict):  # type: ignore[no-untyped-def]
    n_max = coins.shape[0] + 2
    node_r = np.empty(n_max, dtype=np.int64)
    node_c = np.empty(n_max, dtype=np.int64)
    parent = np.empty(n_max, dtype=np.int64)
    node_r[0] = sr
    node_c[0] = sc
    parent[0] = -1
    n = 1
    n_free = free_rows.shape[0]
    for it in range(coins.shape[0]):
        if coins[it] < goal_bias:
            tr = gr
            tc = gc
        else:
            k = min(int(picks[it] * n_free), n_free - 1)
            tr = free_rows[k]
            tc = free_cols[k]
        best = 0
        best_d = 1e300
        for i in range(n):
            d = (node_r[i] - tr) ** 2 + (node_c[i] - tc) ** 2
            if d < best_d:
                best_d = d
                best = i
        dist = math.sqrt(best_d)
        if dist == 0.0:
            continue
        if dist <= step:
            nr, nc = tr, tc
        else:
            nr = math.floor(node_r[best] + (tr - node_r[best]) * step / dist + 0.5)
            nc = math.floor(node_c[best] + (tc - node_c[best]) * step / dist + 0.5)
        if nr == node_r[best] and nc == node_c[best]:
            continue
        if blocked[nr, nc]:
            continue
        status = segment_status(blocked, node_r[best], node_c[best], nr, nc)
        if status == 2 or (strict and status == 1):
            continue
        node_r[n] = nr
        node_c[n] = nc
        parent[n] = best
        n += 1
        if nr == gr and nc == gc:
            return n - 1, node_r, node_c, parent, n, it + 1
        if (nr - gr) ** 2 + (nc - gc) ** 2 <= step * step:
            status = segment_status(blocked, nr, nc, gr, gc)
            if status == 0 or (status == 1 and not strict):
                node_r[n] = gr
                node_c[n] = gc
                parent[n] = n - 1
                n += 1
                return n - 1, node_r, node_c, parent, n, it + 1
    return -1, node_r, node_c, parent, n, coins.shape[0]


class RRTPlanner(GridPlanner):
    """RRT: seeded rapidly-exploring random tree with goal bias and exact grid edge checks."""

    name: ClassVar[str] = "rrt"
    Config = RRTConfig
    config: RRTConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._rng: np.random.Generator | None = None

    def warm_up(self) -> None:
        super().warm_up()
        tiny = np.zeros((3, 3), dtype=bool)
        cells = np.arange(3, dtype=np.int64)
        _rrt(tiny, 0, 0, 2, 2, cells, cells, np.zeros(2), np.zeros(2), 2.0, 1.0, False)

    @property
    def rng(self) -> np.random.Generator:
        if self._rng is None:
            seed = self.config.seed
            self._rng = np.random.default_rng(seed) if seed is not None else self.context.rng(self.instance_id)
        return self._rng

    def solve(self, blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
              factor: np.ndarray | None) -> Solution:
        if start == goal:
            return Solution(True, np.array([start], dtype=np.int64), 1)
        free_rows, free_cols = np.nonzero(~blocked)
        iters = self.config.max_iterations
        coins = self.rng.random(iters)
        picks = self.rng.random(iters)
        end, rows, cols, parent, n, used = _rrt(
            blocked, start[0], start[1], goal[0], goal[1], free_rows.astype(np.int64), free_cols.astype(np.int64),
            coins, picks, float(self.config.step_cells), float(self.config.goal_bias), self.config.strict_corners,
        )
        stats = {"tree_nodes": int(n), "iterations": int(used)}
        if end < 0:
            return Solution(False, expanded=int(n), stats=stats,
                            reason=f"RRT found no path in {iters} iterations ({n} tree nodes)")
        chain = []
        v = int(end)
        while v != -1:
            chain.append((rows[v], cols[v]))
            v = int(parent[v])
        return Solution(True, np.array(chain[::-1], dtype=np.int64), int(n), stats=stats)


PLUGINS = [RRTPlanner]
