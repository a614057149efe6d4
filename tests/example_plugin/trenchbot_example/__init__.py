"""An outside plugin package, written the way a third party would write one.

It registers two plugins through the ``trenchbot`` entry-point group (see this folder's
pyproject.toml): a greedy best-first grid planner and an observer that counts messages.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.hookspecs import hookimpl
from trenchbot.core.kinds import Observer, Planner, PlanResult
from trenchbot.core.messages import Header, Message, OccupancyGrid, Path, Pose2D
from trenchbot.core.plugin import Plugin, PluginConfig

NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class GreedyBestFirst(Planner):
    """Greedy best-first search: expands the cell nearest the goal first (fast, not optimal)."""

    name: ClassVar[str] = "greedy-best-first"

    class Config(PluginConfig):
        occupied_threshold: int = Field(65, ge=1, le=100)
        max_expansions: int = Field(1_000_000, gt=0)

    config: Config

    def plan(self, grid: OccupancyGrid, start: Pose2D, goal: Pose2D) -> PlanResult:
        t0 = time.perf_counter()
        blocked = grid.occupied_mask(self.config.occupied_threshold, unknown_is_occupied=True)
        s, g = grid.world_to_cell(start.x, start.y), grid.world_to_cell(goal.x, goal.y)
        for label, cell in (("start", s), ("goal", g)):
            if not grid.in_bounds(*cell):
                return PlanResult(False, reason=f"{label} {cell} outside the map")
            if blocked[cell]:
                return PlanResult(False, reason=f"{label} {cell} is occupied")
        parent: dict[tuple[int, int], tuple[int, int] | None] = {s: None}
        frontier = [(0.0, s)]
        expanded = 0
        while frontier and expanded < self.config.max_expansions:
            _, cell = heapq.heappop(frontier)
            expanded += 1
            if cell == g:
                break
            for dr, dc in NEIGHBOURS:
                nxt = (cell[0] + dr, cell[1] + dc)
                if nxt in parent or not grid.in_bounds(*nxt) or blocked[nxt]:
                    continue
                if dr and dc and (blocked[cell[0] + dr, cell[1]] or blocked[cell[0], cell[1] + dc]):
                    continue
                parent[nxt] = cell
                heapq.heappush(frontier, (math.hypot(g[0] - nxt[0], g[1] - nxt[1]), nxt))
        if g not in parent:
            return PlanResult(False, expanded=expanded, reason="goal unreachable")
        cells = [g]
        while (prev := parent[cells[-1]]) is not None:
            cells.append(prev)
        cells.reverse()
        arr = np.array(cells, dtype=np.int64)
        points = np.array([grid.cell_to_world(r, c) for r, c in cells])
        path = Path(Header(0.0, grid.frame_id), points)
        return PlanResult(
            True, path=path, cells=arr, length=path.length, expanded=expanded,
            time_ms=(time.perf_counter() - t0) * 1e3,
        )


class MessageCounter(Observer):
    """Counts the messages of a run per source and type."""

    name: ClassVar[str] = "message-counter"

    def on_configure(self) -> None:
        self.counts: dict[str, int] = {}
        self.ended: dict[str, Any] | None = None

    def on_message(self, source: str, message: Message) -> None:
        key = f"{source}:{type(message).__name__}"
        self.counts[key] = self.counts.get(key, 0) + 1

    def on_run_end(self, summary: dict[str, Any]) -> None:
        self.ended = summary


@hookimpl
def trenchbot_register_planners() -> list[type[Plugin]]:
    return [GreedyBestFirst]


@hookimpl
def trenchbot_register_observers() -> list[type[Plugin]]:
    return [MessageCounter]
