""""Improved A*" (the paper's ref. 25): 8-neighbour A* whose path keeps only turning points, after
deleting the middle of every three nodes whose ends are neighbours, so that its diagonals may cut
obstacle vertices (the collision risk forward A* removes)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from trenchbot.plugins.planners.base import GridPlanner, Solution


class ImprovedAStarPlanner(GridPlanner):
    """Improved A* (ref. 25): 8-neighbour A* with redundant-node deletion (may cut obstacle vertices)."""

    name: ClassVar[str] = "improved-astar"

    def solve(self, blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
              factor: np.ndarray | None) -> Solution:
        from trenchbot.plugins.planners.postprocess import delete_redundant_nodes
        from trenchbot.plugins.planners.search import grid_search

        out = grid_search(blocked, start, goal, heuristic="octile", factor=factor)
        if not out.found:
            return Solution(False, expanded=out.expanded,
                            reason=f"goal unreachable: search exhausted after {out.expanded} expansions")
        kept = delete_redundant_nodes(out.cells)
        return Solution(True, kept, out.expanded, stats={"cost": out.cost, "search_nodes": len(out.cells)})


PLUGINS = [ImprovedAStarPlanner]
