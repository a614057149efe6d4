"""PNG drawings of plans: the map, the costmap's inflated band and the path (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.fileio import atomic_savefig
from trenchbot.core.kinds import PlanResult
from trenchbot.core.messages import OccupancyGrid


def _background(grid: OccupancyGrid, costmap: Any) -> np.ndarray:
    image = np.ones((*grid.data.shape, 3))
    if costmap is not None:
        band = costmap.cost.astype(np.float64) / 255.0
        image -= 0.35 * band[..., None] * np.array([0.0, 1.0, 1.0])
        image[costmap.cost >= 253] = (1.0, 0.75, 0.75)
    image[grid.data < 0] = (0.7, 0.7, 0.7)
    image[grid.data >= 65] = (0.1, 0.1, 0.1)
    return image


def _extent(grid: OccupancyGrid) -> tuple[float, float, float, float]:
    x0, y0 = grid.origin.x, grid.origin.y
    return (x0, x0 + grid.width * grid.resolution, y0, y0 + grid.height * grid.resolution)


def draw_plan(grid: OccupancyGrid, costmap: Any, result: PlanResult, start: tuple[float, float],
              goal: tuple[float, float], out: Path, *, title: str = "") -> Path:
    """Draw one plan on its map (row 0 at the bottom, as the grid's y axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7 * grid.height / max(grid.width, 1) + 0.5))
    ax.imshow(_background(grid, costmap), origin="lower", extent=_extent(grid), interpolation="nearest")
    if result.path is not None and len(result.path):
        pts = result.path.points
        ax.plot(pts[:, 0], pts[:, 1], "-o", color="tab:blue", ms=3, lw=1.5)
    ax.plot(*start, "s", color="tab:green", ms=8)
    ax.plot(*goal, "*", color="tab:red", ms=12)
    status = (f"{result.length:.2f} m, {result.inflections} inflections, {result.corner_cuts} corner cuts"
              if result.found else f"no path: {result.reason}")
    ax.set_title(f"{title}: {status}", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def draw_scenes(scenes: Sequence[Any], planners: Sequence[str], out: Path) -> Path:
    """One panel per scene with every planner's path (RRT with seed 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from trenchbot.plugins.planners.cli import make_planner

    colours = ["tab:blue", "tab:orange", "tab:purple", "tab:green", "tab:brown"]
    fig, axes = plt.subplots(1, len(scenes), figsize=(5 * len(scenes), 5.3))
    for ax, scene in zip(np.atleast_1d(axes), scenes, strict=True):
        costmap = None
        for colour, name in zip(colours, planners, strict=False):
            planner = make_planner(name, {})
            result = planner.plan(scene.grid, scene.start, scene.goal)
            if costmap is None:
                costmap = planner.costmap(scene.grid)
                ax.imshow(_background(scene.grid, costmap), origin="lower", extent=_extent(scene.grid),
                          interpolation="nearest")
            if result.path is not None:
                pts = result.path.points
                ax.plot(pts[:, 0], pts[:, 1], "-", color=colour, lw=1.4, label=f"{name} ({result.inflections})")
        ax.plot(scene.start.x, scene.start.y, "s", color="green", ms=7)
        ax.plot(scene.goal.x, scene.goal.y, "*", color="red", ms=11)
        ax.set_title(scene.name)
        ax.legend(fontsize=7, loc="center")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return out
