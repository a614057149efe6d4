"""A* on the grid: 8 neighbours, octile heuristic, no corner cutting. Optimal under the MovingAI rule."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from trenchbot.plugins.planners.base import GridPlanner, Solution


class AStarPlanner(GridPlanner):
    """A*: 8-neighbour, octile heuristic, no corner cutting (optimal shortest path)."""

    name: ClassVar[str] = "astar"
    heuristic: ClassVar[str] = "octile"

    def solve(self, blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
              factor: np.ndarray | None) -> Solution:
        from trenchbot.plugins.planners.search import grid_search

        out = grid_search(blocked, start, goal, heuristic=self.heuristic, factor=factor)
        if not out.found:
            return Solution(False, expanded=out.expanded,
                            reason=f"goal unreachable: search exhausted after {out.expanded} expansions")
        return Solution(True, out.cells, out.expanded, stats={"cost": out.cost})


PLUGINS = [AStarPlanner]
