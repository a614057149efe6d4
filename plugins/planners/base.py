"""The shared frame of every grid planner: costmap, input checks, smoothing, statistics.

A planner subclass implements :meth:`GridPlanner.solve` on a boolean obstacle grid and (row, col)
cells. Two entry points use it:

- :meth:`GridPlanner.plan` (the ``Planner`` interface): an :class:`OccupancyGrid` and poses in
  metres; obstacles are inflated into a :class:`~trenchbot.plugins.planners.costmap.Costmap` by the
  robot's inscribed radius first.
- :meth:`GridPlanner.plan_cells` (the grid-level API, used by the MovingAI runner): a boolean
  obstacle array and (row, col) start/goal; lengths in cells.

Invalid input raises typed errors (:class:`OutOfBounds`, :class:`StartOccupied`,
:class:`GoalOccupied`); an unreachable goal returns ``found=False`` with the reason.
"""

from __future__ import annotations

import abc
import hashlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.errors import GoalOccupied, OutOfBounds, PlanningError, StartOccupied
from trenchbot.core.kinds import Planner, PlanResult
from trenchbot.core.messages import Header, OccupancyGrid, Path, Pose2D
from trenchbot.core.plugin import PluginConfig


class GridPlannerConfig(PluginConfig):
    """Parameters every grid planner shares (costmap and post-processing)."""

    inflate: bool = Field(True, description="inflate obstacles by the inscribed radius (plan() only)")
    inscribed_radius: float | None = Field(None, ge=0, description="m; default: the robot's width / 2")
    inflation_radius: float = Field(0.55, ge=0, description="m, end of the cost gradient (Nav2 default)")
    cost_scaling_factor: float = Field(3.0, ge=0, description="Nav2's exponential decay rate, 1/m")
    cost_weight: float = Field(0.0, ge=0, description="step cost x (1 + w * cost / 252); 0 = shortest path")
    occupied_threshold: int = Field(65, ge=1, le=100, description="occupancy >= this is an obstacle")
    unknown: str = Field("blocked", pattern="^(blocked|lethal|free)$", description="unknown cells: blocked | lethal | free")
    smooth: bool = Field(False, description="apply the paper's smoothing (section 3.4 III) to the path")


@dataclass(slots=True)
class Solution:
    """What :meth:`GridPlanner.solve` returns: the waypoint cells (row, col) or the reason for none."""

    found: bool
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    expanded: int = 0
    reason: str = ""
    fallback_used: bool = False
    stats: dict[str, Any] = field(default_factory=dict)
    #: the grid the smoothing step must keep clear of (default: the planning grid)
    smooth_grid: np.ndarray | None = None


class GridPlanner(Planner, abc.ABC):
    """Base of the grid planners; see the module docstring."""

    Config: ClassVar[type[PluginConfig]] = GridPlannerConfig
    config: GridPlannerConfig
    #: the smoothing step may cut obstacle corners (never true for the built-in planners)
    smooth_allows_corners: ClassVar[bool] = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._costmap_key: tuple[Any, ...] | None = None
        self._costmap: Any = None

    def on_activate(self) -> None:
        self.warm_up()

    def warm_up(self) -> None:
        """Load the compiled kernels (numba) now, so that the first plan's time is the plan's."""
        from trenchbot.plugins.planners.geometry import path_stats
        from trenchbot.plugins.planners.postprocess import smooth_path
        from trenchbot.plugins.planners.search import grid_search

        tiny = np.zeros((3, 3), dtype=bool)
        for weighted in (False, True):
            grid_search(tiny, (0, 0), (2, 2), weighted=weighted, forward=weighted)
        waypoints = np.array([[0, 0], [1, 1], [2, 2]], dtype=np.int64)
        smooth_path(waypoints, tiny)
        path_stats(waypoints, tiny, np.zeros((3, 3)))

    # ------------------------------------------------------------------ to implement

    @abc.abstractmethod
    def solve(self, blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
              factor: np.ndarray | None) -> Solution:
        """Plan on ``blocked`` (bool, rows x cols) between free, in-bounds cells."""

    # ------------------------------------------------------------------ grid-level API

    def plan_cells(
        self,
        blocked: np.ndarray,
        start: tuple[int, int],
        goal: tuple[int, int],
        *,
        factor: np.ndarray | None = None,
        resolution: float = 1.0,
        clearance: np.ndarray | None = None,
    ) -> PlanResult:
        """Plan between (row, col) cells of a boolean obstacle grid; lengths in cells x ``resolution``.

        ``clearance`` (cells, per cell) measures ``min_clearance``; by default it is computed from
        ``blocked``. ``time_ms`` covers the search and the post-processing, not the statistics.
        """
        grid = np.asarray(blocked)
        if grid.ndim != 2:
            raise PlanningError(f"obstacle grid must be 2-D, got shape {grid.shape}")
        grid = np.ascontiguousarray(grid, dtype=np.bool_)
        rows, cols = grid.shape
        s = (int(start[0]), int(start[1]))
        g = (int(goal[0]), int(goal[1]))
        for label, cell in (("start", s), ("goal", g)):
            if not (0 <= cell[0] < rows and 0 <= cell[1] < cols):
                raise OutOfBounds(f"{label} cell (row {cell[0]}, col {cell[1]}) is outside the {rows} x {cols} grid")
        if grid[s]:
            raise StartOccupied(f"start cell (row {s[0]}, col {s[1]}) is an obstacle")
        if grid[g]:
            raise GoalOccupied(f"goal cell (row {g[0]}, col {g[1]}) is an obstacle")
        t0 = time.perf_counter()
        sol = self.solve(grid, s, g, factor)
        waypoints = sol.waypoints
        raw_inflections = None
        if sol.found and self.config.smooth:
            from trenchbot.plugins.planners.geometry import inflection_count
            from trenchbot.plugins.planners.postprocess import smooth_path

            raw_inflections = inflection_count(waypoints)
            keep_clear = grid if sol.smooth_grid is None else sol.smooth_grid
            waypoints = smooth_path(waypoints, keep_clear, allow_corner=self.smooth_allows_corners)
        elapsed = (time.perf_counter() - t0) * 1000.0
        stats = dict(sol.stats)
        if not sol.found:
            return PlanResult(False, time_ms=elapsed, expanded=sol.expanded, reason=sol.reason,
                              fallback_used=sol.fallback_used, stats=stats)
        from trenchbot.plugins.planners.geometry import dense_cells, path_stats

        ps = path_stats(waypoints, grid, clearance)
        stats["waypoints"] = waypoints
        stats["collisions"] = ps.collisions
        if raw_inflections is not None:
            stats["inflections_before_smoothing"] = raw_inflections
        return PlanResult(
            True,
            cells=dense_cells(waypoints),
            length=ps.length_cells * resolution,
            time_ms=elapsed,
            expanded=sol.expanded,
            inflections=ps.inflections,
            min_clearance=ps.min_clearance_cells * resolution,
            corner_cuts=ps.corner_cuts,
            fallback_used=sol.fallback_used,
            reason=sol.reason,
            stats=stats,
        )

    # ------------------------------------------------------------------ Planner interface

    def inscribed_radius(self) -> float:
        radius = self.config.inscribed_radius
        return float(self.context.robot.inscribed_radius if radius is None else radius)

    def costmap(self, grid: OccupancyGrid) -> Any:
        """The costmap of ``grid`` (cached while the grid's content and the parameters are unchanged)."""
        from trenchbot.plugins.planners.costmap import build_costmap

        digest = hashlib.blake2b(np.ascontiguousarray(grid.data).tobytes(), digest_size=16).digest()
        key = (grid.data.shape, grid.resolution, digest, self.inscribed_radius(), self.config.model_dump_json())
        if key != self._costmap_key:
            cfg = self.config
            self._costmap = build_costmap(
                grid,
                inscribed_radius=self.inscribed_radius(),
                inflation_radius=cfg.inflation_radius,
                cost_scaling_factor=cfg.cost_scaling_factor,
                occupied_threshold=cfg.occupied_threshold,
                unknown=cfg.unknown,
                inflate=cfg.inflate,
            )
            self._costmap_key = key
        return self._costmap

    def plan(self, grid: OccupancyGrid, start: Pose2D, goal: Pose2D) -> PlanResult:
        """Plan from ``start`` to ``goal`` (metres, the grid's frame) on the inflated costmap.

        ``time_ms`` excludes building the costmap (``stats['costmap_ms']``). ``path`` holds the
        waypoints (cell centres), ``cells`` the 8-connected cell chain through them.
        """
        if grid.width == 0 or grid.height == 0:
            raise OutOfBounds(f"the map is empty ({grid.height} x {grid.width} cells)")
        for label, pose in (("start", start), ("goal", goal)):
            if not (math.isfinite(pose.x) and math.isfinite(pose.y)):
                raise OutOfBounds(f"{label} ({pose.x}, {pose.y}) is not a finite position")
        cells = {}
        for label, pose in (("start", start), ("goal", goal)):
            row, col = grid.world_to_cell(pose.x, pose.y)
            if not grid.in_bounds(row, col):
                x0, y0 = grid.origin.x, grid.origin.y
                x1, y1 = x0 + grid.width * grid.resolution, y0 + grid.height * grid.resolution
                raise OutOfBounds(
                    f"{label} ({pose.x:.3f}, {pose.y:.3f}) m is outside the map "
                    f"[{x0:.3f}, {x1:.3f}] x [{y0:.3f}, {y1:.3f}] m"
                )
            cells[label] = (row, col)
        t0 = time.perf_counter()
        cm = self.costmap(grid)
        costmap_ms = (time.perf_counter() - t0) * 1000.0
        blocked = cm.blocked
        for label, error in (("start", StartOccupied), ("goal", GoalOccupied)):
            row, col = cells[label]
            if blocked[row, col]:
                pose = start if label == "start" else goal
                what = {254: "an obstacle", 253: "within the robot's inscribed radius "
                        f"({self.inscribed_radius():.3f} m) of an obstacle", 255: "unknown space"}
                raise error(f"{label} ({pose.x:.3f}, {pose.y:.3f}) m, cell (row {row}, col {col}) is "
                            f"{what.get(int(cm.cost[row, col]), 'blocked')}")
        clearance = cm.distance / grid.resolution
        result = self.plan_cells(blocked, cells["start"], cells["goal"],
                                 factor=cm.step_factor(self.config.cost_weight),
                                 resolution=grid.resolution, clearance=clearance)
        result.stats["costmap_ms"] = costmap_ms
        if result.found:
            waypoints = result.stats["waypoints"]
            res = grid.resolution
            xs = grid.origin.x + (waypoints[:, 1] + 0.5) * res
            ys = grid.origin.y + (waypoints[:, 0] + 0.5) * res
            result.path = Path(Header(grid.stamp, grid.frame_id), np.column_stack([xs, ys]))
        return result
