"""Run a grid planner over MovingAI scenario queries, check every answer, summarise.

Each query becomes one record (the ``trenchbot plan MAP.map --scen ...`` JSON lines): MovingAI
(x, y) cells, the planner's length beside the scenario's optimum, time, expansions, inflections and
the path's cells, every step to an 8-neighbour. Every path is checked: it starts and ends at the
query's cells, each step goes to an 8-neighbour, every cell is free and no diagonal step cuts an
obstacle corner (``legal``). Invalid queries (start/goal outside or blocked) give ``found: false``
with the reason, never an abort.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from trenchbot.core import jsonout
from trenchbot.core.errors import PlanningError
from trenchbot.plugins.planners.base import GridPlanner
from trenchbot.plugins.planners.movingai import GridMap, Query, check_query_fits, read_map, read_scen

REL_TOLERANCE = 1e-5


def cell_path_problem(blocked: np.ndarray, cells: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> str:
    """Why ``cells`` (row, col) is not a legal MovingAI path from start to goal; '' when it is."""
    if len(cells) == 0:
        return "empty path"
    if tuple(cells[0]) != tuple(start) or tuple(cells[-1]) != tuple(goal):
        return f"path runs {tuple(cells[0])} -> {tuple(cells[-1])}, not {start} -> {goal}"
    rows, cols = blocked.shape
    if (cells[:, 0] < 0).any() or (cells[:, 0] >= rows).any() or (cells[:, 1] < 0).any() or (cells[:, 1] >= cols).any():
        return "path leaves the map"
    if blocked[cells[:, 0], cells[:, 1]].any():
        i = int(np.argmax(blocked[cells[:, 0], cells[:, 1]]))
        return f"cell {i} {tuple(cells[i])} is blocked"
    d = np.diff(cells, axis=0)
    cheb = np.abs(d).max(axis=1) if len(d) else np.zeros(0)
    if (cheb != 1).any():
        i = int(np.argmax(cheb != 1))
        return f"step {i} {tuple(cells[i])} -> {tuple(cells[i + 1])} is not to an 8-neighbour"
    diag = np.flatnonzero((d[:, 0] != 0) & (d[:, 1] != 0))
    side_a = blocked[cells[diag, 0] + d[diag, 0], cells[diag, 1]]
    side_b = blocked[cells[diag, 0], cells[diag, 1] + d[diag, 1]]
    cut = side_a | side_b
    if cut.any():
        i = int(diag[np.argmax(cut)])
        return f"diagonal step {i} {tuple(cells[i])} -> {tuple(cells[i + 1])} cuts an obstacle corner"
    return ""


def grid_length(cells: np.ndarray) -> float:
    """Octile length of a cell chain."""
    if len(cells) < 2:
        return 0.0
    d = np.abs(np.diff(cells, axis=0))
    diagonal = (d[:, 0] == 1) & (d[:, 1] == 1)
    return float(np.count_nonzero(diagonal) * math.sqrt(2.0) + np.count_nonzero(~diagonal))


def polyline_length(points: np.ndarray) -> float:
    """Euclidean length of a chain of (row, col) or (x, y) points."""
    if len(points) < 2:
        return 0.0
    d = np.diff(np.asarray(points, dtype=np.float64), axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def run_query(planner: GridPlanner, grid: GridMap, query: Query, clearance: np.ndarray | None = None) -> dict[str, Any]:
    """One query as a JSON-ready record.

    ``path`` is the 8-connected cell chain and ``grid_length`` its octile length; ``waypoints`` are
    the planner's waypoints (after smoothing, for a planner that smooths: forward A*) in the same
    (x, y) = (column, row) cells, and ``length`` is their polyline length. For an unsmoothed path
    the waypoints lie on the cell chain and both lengths agree.
    """
    record: dict[str, Any] = {"query": query.index, "start": list(query.start), "goal": list(query.goal)}
    try:
        result = planner.plan_cells(grid.blocked, query.start_cell, query.goal_cell, clearance=clearance)
    except PlanningError as exc:
        record.update(found=False, length=None, optimal=query.optimal, time_ms=0.0, expanded=0,
                      inflections=0, path=[], waypoints=[], grid_length=None,
                      reason=f"{type(exc).__name__}: {exc}", legal=False)
        return record
    cells = result.cells
    problem = cell_path_problem(grid.blocked, cells, query.start_cell, query.goal_cell) if result.found else ""
    waypoints = np.asarray(result.stats.get("waypoints", cells) if result.found else np.zeros((0, 2)), dtype=np.int64)
    waypoints = waypoints.reshape(-1, 2)
    record.update(
        found=result.found,
        length=polyline_length(waypoints) if result.found else None,
        optimal=query.optimal,
        time_ms=result.time_ms,
        expanded=result.expanded,
        inflections=result.inflections,
        path=[[int(c), int(r)] for r, c in cells],
        waypoints=[[int(c), int(r)] for r, c in waypoints],
        grid_length=grid_length(cells) if result.found else None,
        corner_cuts=result.corner_cuts,
        min_clearance=result.min_clearance if result.found else None,
        fallback_used=result.fallback_used,
        legal=result.found and not problem,
        reason=problem or result.reason,
    )
    return record


@dataclass(slots=True)
class Summary:
    """Aggregate of one planner over one scenario file."""

    scen: str
    planner: str
    queries: int = 0
    found: int = 0
    optimal_matches: int = 0
    illegal: int = 0
    corner_cuts: int = 0
    fallbacks: int = 0
    max_rel_error: float = 0.0
    ratios: list[float] = field(default_factory=list)
    times_ms: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def add(self, record: dict[str, Any]) -> None:
        self.queries += 1
        self.times_ms.append(float(record["time_ms"]))
        if not record["found"]:
            self.failures.append(f"query {record['query']}: not found ({record.get('reason', '')})")
            return
        self.found += 1
        optimal = float(record["optimal"])
        length = float(record["length"])
        rel = abs(length - optimal) / max(optimal, 1e-12) if optimal > 0 else abs(length)
        self.max_rel_error = max(self.max_rel_error, rel)
        self.optimal_matches += rel <= REL_TOLERANCE
        if optimal > 0:
            self.ratios.append(length / optimal)
        if not record["legal"]:
            self.illegal += 1
            self.failures.append(f"query {record['query']}: illegal path ({record['reason']})")
        self.corner_cuts += int(record.get("corner_cuts", 0))
        self.fallbacks += bool(record.get("fallback_used"))

    def as_dict(self) -> dict[str, Any]:
        ratios = np.asarray(self.ratios) if self.ratios else np.asarray([math.nan])
        return {
            "scen": self.scen, "planner": self.planner, "queries": self.queries, "found": self.found,
            "optimal_matches": self.optimal_matches, "max_rel_error": self.max_rel_error,
            "illegal": self.illegal, "corner_cuts": self.corner_cuts, "fallbacks": self.fallbacks,
            "length_ratio_mean": float(np.mean(ratios)), "length_ratio_max": float(np.max(ratios)),
            "median_ms": float(np.median(self.times_ms)) if self.times_ms else math.nan,
            "failures": self.failures[:20],
        }


def map_for_scen(scen: Path, maps_dir: Path | None = None) -> Path:
    """The ``.map`` a scenario file names (looked up beside it, in ``maps_dir`` or ``../maps``)."""
    queries = read_scen(scen)
    if not queries:
        raise PlanningError(f"{scen}: no queries")
    name = Path(queries[0].map_name).name
    for folder in (maps_dir, scen.parent, scen.parent.parent / "maps"):
        if folder is not None and (folder / name).is_file():
            return folder / name
    raise PlanningError(f"{scen}: its map {name} is not beside it nor in ../maps")


def iter_queries(queries: Sequence[Query], limit: int | None, sample: int | None, seed: int) -> Iterator[Query]:
    """The first ``limit`` queries, or a seeded sample of ``sample`` of them (in file order)."""
    chosen = list(queries[:limit] if limit else queries)
    if sample and sample < len(chosen):
        picks = np.sort(np.random.default_rng(seed).choice(len(chosen), size=sample, replace=False))
        chosen = [chosen[i] for i in picks]
    yield from chosen


def run_scenario(
    planner: GridPlanner,
    map_path: str | Path,
    scen_path: str | Path,
    *,
    limit: int | None = None,
    sample: int | None = None,
    seed: int = 0,
    out: IO[str] | None = None,
) -> Summary:
    """Run ``planner`` on the queries of one scenario file; write JSON lines to ``out`` if given."""
    from trenchbot.plugins.planners.geometry import clearance_field

    grid = read_map(map_path)
    queries = read_scen(scen_path)
    summary = Summary(Path(scen_path).name, planner.name)
    clearance = clearance_field(grid.blocked)
    for query in iter_queries(queries, limit, sample, seed):
        check_query_fits(query, grid, str(scen_path))
        record = run_query(planner, grid, query, clearance)
        summary.add(record)
        if out is not None:
            out.write(jsonout.dumps(record) + "\n")
    return summary
