"""Planner tasks: one Table 1 cell (a planner on one trench scene) and one MovingAI scenario file.

Both reuse the planners area's own code (``trenchbot.plugins.planners``): the scenes and risk
rule of ``table1``, the query runner and summary of ``scenarios``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import ConfigError


def run_table1_cell(params: dict[str, Any]) -> dict[str, Any]:
    """One planner on one Table 1 scene.

    Parameters: ``planner`` (registered name), ``scene`` (1, 2, 3: Table 1's column), ``smooth``
    (the shared smoothing step for the baselines; forward A* always smooths), ``repeats`` (timed
    plans after one warm-up), ``scene_seed`` (debris placement), ``seed`` (the planner's seed: RRT's
    random tree; the deterministic planners give the same path for every seed, only the timing
    differs).
    """
    from trenchbot.core.context import RuntimeContext
    from trenchbot.plugins.planners.cli import make_planner
    from trenchbot.plugins.planners.scenes import table1_scenes
    from trenchbot.plugins.planners.table1 import risk_of

    name = str(params["planner"])
    scenes = table1_scenes(int(params.get("scene_seed", 0)))
    index = int(params.get("scene", 1))
    if not 1 <= index <= len(scenes):
        raise ConfigError(f"scene must be 1..{len(scenes)}, got {index}", key_path="params.scene")
    scene = scenes[index - 1]
    repeats = int(params.get("repeats", 5))
    planner_params: dict[str, Any] = dict(params.get("planner_params", {}))
    if name != "forward-astar":
        planner_params.setdefault("smooth", bool(params.get("smooth", False)))
    seed = int(params["seed"])
    planner = make_planner(name, planner_params, seed)
    warm = planner.plan(scene.grid, scene.start, scene.goal)  # compiles numba code, fills caches
    if name == "rrt":  # a fresh tree with the run's seed: the warm-up consumed random numbers
        planner = make_planner(name, planner_params, seed)
        results = [planner.plan(scene.grid, scene.start, scene.goal)]
        times = [results[0].time_ms]
        for _ in range(repeats - 1):
            times.append(make_planner(name, planner_params, seed).plan(scene.grid, scene.start, scene.goal).time_ms)
    else:
        results = [planner.plan(scene.grid, scene.start, scene.goal) for _ in range(repeats)]
        times = [r.time_ms for r in results]
    result = results[0] if results else warm
    radius = RuntimeContext().robot.inscribed_radius
    risk = risk_of(result, radius, scene.grid.resolution)
    return {
        "found": bool(result.found),
        "time_ms": float(np.median(times)),
        "inflections": int(result.inflections) if result.found else None,
        "length_m": float(result.length) if result.found else None,
        "corner_cuts": int(result.corner_cuts) if result.found else None,
        "min_clearance_m": float(result.min_clearance) if result.found else None,
        "high_risk": (risk == "high") if result.found else None,
        "fallback_used": bool(result.fallback_used),
        "scene_name": scene.name,
    }


def run_movingai_file(params: dict[str, Any]) -> dict[str, Any]:
    """One planner on the queries of one MovingAI ``.scen`` file (a seeded ``sample`` of them, or all).

    ``scen`` is a file group ``{scen: ..., map: ...}`` (both enter the run id), or the scenario alone:
    then the map it names is looked up in ``maps_dir`` (default ``../maps`` beside the scenario). Metrics: queries, found, share of optimal lengths (relative error <= 1e-5),
    illegal paths, corner cuts, mean length / optimal, median time per query.
    """
    from trenchbot.plugins.planners.cli import make_planner
    from trenchbot.plugins.planners.scenarios import map_for_scen, run_scenario

    files = params["scen"]
    if isinstance(files, dict):  # a file group {scen: ..., map: ...}
        scen, map_path = Path(files["scen"]), Path(files["map"]) if files.get("map") else None
    else:
        scen, map_path = Path(files), None
    maps_dir = Path(params["maps_dir"]) if params.get("maps_dir") else None
    sample = params.get("sample")
    planner = make_planner(str(params["planner"]), dict(params.get("planner_params", {})), int(params["seed"]))
    summary = run_scenario(planner, map_path or map_for_scen(scen, maps_dir), scen, sample=int(sample) if sample else None,
                           seed=int(params["seed"])).as_dict()
    queries = max(1, int(summary["queries"]))
    return {
        "queries": int(summary["queries"]),
        "found_fraction": summary["found"] / queries,
        "optimal_fraction": summary["optimal_matches"] / queries,
        "max_rel_error": float(summary["max_rel_error"]),
        "illegal": int(summary["illegal"]),
        "corner_cuts": int(summary["corner_cuts"]),
        "fallbacks": int(summary["fallbacks"]),
        "length_ratio_mean": _finite(summary["length_ratio_mean"]),
        "median_ms": _finite(summary["median_ms"]),
        "first_failure": summary["failures"][0] if summary["failures"] else "",
    }


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
