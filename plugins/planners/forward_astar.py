"""Forward A* (the paper's section 3.4 I-III; ../shared/docs/paper-notes.md).

I.   Search scope: from each node only the 5 of 8 neighbour directions nearest to the direction
     from that node to the goal (eq. 13); F = G + (1 + r_c / R) H (eq. 14), r_c the node's and R
     the start's Euclidean distance to the goal, H octile. Weighted: paths need not be optimal.
II.  Collision risk: no diagonal passes an occupied cell's corner (no corner cutting), and nodes
     within ``risk_margin_cells`` (Chebyshev) of an obstacle are deleted from the search, keeping
     a margin beyond the costmap's inflation (start and goal exempt).
III. Smoothing: the paper's smoothing with strict (corner-free) line-of-sight checks against the
     grid the search used (so the risk margin survives smoothing).

A forward-only search can fail where a U-turn is needed, and the margin can close a narrow gap.
Then the planner falls back, in order, to the forward search without the margin, the 8-neighbour
search with it and the 8-neighbour search without it, and says so (``fallback_used``,
``stats['stage']``, ``reason``).
"""

from __future__ import annotations

import hashlib
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.plugins.planners.base import GridPlanner, GridPlannerConfig, Solution


class ForwardAStarConfig(GridPlannerConfig):
    smooth: bool = Field(True, description="the paper's smoothing step (part of forward A*)")
    forward: bool = Field(True, description="five forward directions only (section 3.4 I)")
    weighted: bool = Field(True, description="F = G + (1 + r_c/R) H (eq. 14)")
    risk_margin_cells: int = Field(1, ge=0, le=10, description="delete nodes this close (cells) to an obstacle")
    fallback: bool = Field(True, description="fall back to the full 8-neighbour search when the forward one fails")


class ForwardAStarPlanner(GridPlanner):
    """Forward A* (paper 3.4): 5 forward directions, weighted heuristic, risk deletion, smoothing, fallback."""

    name: ClassVar[str] = "forward-astar"
    Config = ForwardAStarConfig
    config: ForwardAStarConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._risk_key: tuple[Any, ...] | None = None
        self._risk: np.ndarray | None = None

    def _risk_grid(self, blocked: np.ndarray) -> np.ndarray:
        margin = self.config.risk_margin_cells
        key = (blocked.shape, margin, hashlib.blake2b(blocked.tobytes(), digest_size=16).digest())
        if key != self._risk_key or self._risk is None:
            from scipy.ndimage import maximum_filter

            self._risk = maximum_filter(blocked.view(np.uint8), size=2 * margin + 1, mode="constant", cval=0) > 0
            self._risk_key = key
        return self._risk

    def stages(self) -> list[tuple[str, bool, bool]]:
        """(name, forward, with risk margin) in the order tried: the margin is dropped before the
        forward restriction, so a narrow gap does not cost the forward search."""
        cfg = self.config
        margin = cfg.risk_margin_cells > 0
        first = "forward" if cfg.forward else "8-neighbour"
        order = [(first, cfg.forward, margin)]
        if cfg.fallback:
            if margin:
                order.append((f"{first}, no risk margin", cfg.forward, False))
            if cfg.forward:
                order.append(("8-neighbour", False, margin))
                if margin:
                    order.append(("8-neighbour, no risk margin", False, False))
        return order

    def solve(self, blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
              factor: np.ndarray | None) -> Solution:
        from trenchbot.plugins.planners.search import grid_search

        expanded = 0
        tried: list[str] = []
        for index, (stage, forward, margin) in enumerate(self.stages()):
            grid = blocked
            if margin:
                grid = self._risk_grid(blocked).copy()
                grid[start] = False
                grid[goal] = False
            out = grid_search(grid, start, goal, heuristic="octile", weighted=self.config.weighted,
                              forward=forward, factor=factor)
            expanded += out.expanded
            tried.append(stage)
            if out.found:
                reason = "" if index == 0 else f"{tried[0]} search failed; fell back to: {stage}"
                return Solution(True, out.cells, expanded, reason=reason, fallback_used=index > 0,
                                stats={"stage": stage, "stages_tried": tried, "cost": out.cost}, smooth_grid=grid)
        return Solution(False, expanded=expanded, fallback_used=len(tried) > 1,
                        reason=f"goal unreachable: every search failed ({', '.join(tried)})",
                        stats={"stages_tried": tried})


PLUGINS = [ForwardAStarPlanner]
