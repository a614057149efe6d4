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

    Parameters: ``planner`` (registered name), ``scene`` (1, 2, 3: Table 1's column), ``scenes``
    (``sim``: ground-truth grids of three simulated trench worlds, the default; ``grid``: three
    drawn trench grids), ``smooth`` (the shared smoothing step on the timed path of the baselines;
    forward A* always smooths), ``repeats`` (timed plans after one warm-up), ``scene_seed`` (obstacle
    placement), ``seed`` (the planner's seed: RRT's random tree; the deterministic planners give the
    same path for every seed, only the timing differs).

    Metrics of the planner's own path: ``time_ms`` (median over the repeats), ``inflections``,
    ``length_m``, ``corner_cuts``, ``min_clearance_m``, ``high_risk`` (the rule of
    ``trenchbot.plugins.planners.table1.risk_of``), ``found``, ``fallback_used``; and of the same
    planner with the shared smoothing step (same seed): ``inflections_smoothed``,
    ``high_risk_smoothed``, ``length_m_smoothed``, ``corner_cuts_smoothed``,
    ``min_clearance_m_smoothed`` (forward A*: its own path, which is already smoothed).
    """
    from trenchbot.core.context import RuntimeContext
    from trenchbot.plugins.planners.cli import make_planner
    from trenchbot.plugins.planners.scenes import table1_scenes
    from trenchbot.plugins.planners.table1 import risk_of

    name = str(params["planner"])
    source = str(params.get("scenes", "sim"))
    if source not in ("sim", "grid"):
        raise ConfigError(f"scenes must be sim or grid, got {source!r}", key_path="params.scenes")
    scenes = table1_scenes(int(params.get("scene_seed", 0)), source)
    index = int(params.get("scene", 1))
    if not 1 <= index <= len(scenes):
        raise ConfigError(f"scene must be 1..{len(scenes)}, got {index}", key_path="params.scene")
    scene = scenes[index - 1]
    repeats = int(params.get("repeats", 5))
    if repeats < 1:
        raise ConfigError(f"repeats must be at least 1, got {repeats}", key_path="params.repeats")
    planner_params: dict[str, Any] = dict(params.get("planner_params", {}))
    if name != "forward-astar":
        planner_params.setdefault("smooth", bool(params.get("smooth", False)))
    seed = int(params["seed"])
    planner = make_planner(name, planner_params, seed)
    planner.plan(scene.grid, scene.start, scene.goal)  # compiles numba code, fills caches
    if name == "rrt":  # a fresh tree with the run's seed: the warm-up consumed random numbers
        planner = make_planner(name, planner_params, seed)
        results = [planner.plan(scene.grid, scene.start, scene.goal)]
        times = [results[0].time_ms]
        for _ in range(repeats - 1):
            times.append(make_planner(name, planner_params, seed).plan(scene.grid, scene.start, scene.goal).time_ms)
    else:
        results = [planner.plan(scene.grid, scene.start, scene.goal) for _ in range(repeats)]
        times = [r.time_ms for r in results]
    result = results[0]
    if name == "forward-astar" or planner_params.get("smooth"):
        smoothed = result
    else:
        smoothed = make_planner(name, {**planner_params, "smooth": True}, seed).plan(scene.grid, scene.start, scene.goal)
    radius = RuntimeContext().robot.inscribed_radius
    metrics: dict[str, Any] = {"time_ms": float(np.median(times)), "fallback_used": bool(result.found and result.fallback_used),
                               "scene_name": scene.name}
    for suffix, res in (("", result), ("_smoothed", smoothed)):
        found = bool(res.found)
        metrics[f"found{suffix}"] = found
        metrics[f"inflections{suffix}"] = int(res.inflections) if found else None
        metrics[f"length_m{suffix}"] = float(res.length) if found else None
        metrics[f"corner_cuts{suffix}"] = int(res.corner_cuts) if found else None
        metrics[f"min_clearance_m{suffix}"] = float(res.min_clearance) if found else None
        metrics[f"high_risk{suffix}"] = (risk_of(res, radius, scene.grid.resolution) == "high") if found else None
    return metrics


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
        "found": int(summary["found"]),
        "optimal_matches": int(summary["optimal_matches"]),
        "found_fraction": summary["found"] / queries,
        "optimal_fraction": summary["optimal_matches"] / queries,
        "max_rel_error": float(summary["max_rel_error"]),
        "illegal": int(summary["illegal"]),
        "corner_cuts": int(summary["corner_cuts"]),
        "fallbacks": int(summary["fallbacks"]),
        "length_ratio_mean": _finite(summary["length_ratio_mean"]),
        "length_ratio_max": _finite(summary["length_ratio_max"]),
        "median_ms": _finite(summary["median_ms"]),
        "first_failure": summary["failures"][0] if summary["failures"] else "",
    }


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
