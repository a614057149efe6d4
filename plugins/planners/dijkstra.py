"""Dijkstra on the grid: the same search as A* with a zero heuristic (uniform-cost search)."""

from __future__ import annotations

from typing import ClassVar

from trenchbot.plugins.planners.astar import AStarPlanner


class DijkstraPlanner(AStarPlanner):
    """Dijkstra: 8-neighbour uniform-cost search, no corner cutting (optimal, no heuristic)."""

    name: ClassVar[str] = "dijkstra"
    heuristic: ClassVar[str] = "zero"


PLUGINS = [DijkstraPlanner]
