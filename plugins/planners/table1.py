"""The paper's Table 1: forward A* against improved A*, RRT and Dijkstra on three trench scenes.

Per planner and scene: mean planning time (search + post-processing, costmap excluded; the
deterministic planners over ``repeats`` runs after one warm-up, RRT over ``rrt_seeds`` seeds, one
run each), inflection points of the planner's own path and of the same path after the shared
smoothing step, and the collision risk. The risk rule (ours; the paper gives only low/high):
**high** when a path segment cuts an obstacle corner or enters an obstacle of the costmap, or when
the path comes closer to a real obstacle than the inscribed radius plus one cell; else **low**.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.context import RuntimeContext
from trenchbot.core.kinds import PlanResult
from trenchbot.plugins.planners.scenes import Scene, table1_scenes

PLANNERS = ["forward-astar", "improved-astar", "rrt", "dijkstra"]
PAPER: dict[str, dict[str, list[Any]]] = {
    "forward-astar": {"time_ms": [11.78, 12.12, 12.45], "inflections": [3, 3, 4], "risk": ["low", "low", "low"]},
    "improved-astar": {"time_ms": [13.57, 13.56, 15.01], "inflections": [5, 6, 5], "risk": ["high"] * 3},
    "rrt": {"time_ms": [6.28, 6.96, 8.45], "inflections": [11, 9, 16], "risk": ["high"] * 3},
    "dijkstra": {"time_ms": [14.28, 14.75, 15.46], "inflections": [7, 8, 6], "risk": ["high"] * 3},
}


def risk_of(result: PlanResult, inscribed_radius: float, resolution: float) -> str:
    """'high' or 'low' by the rule in the module docstring ('none' without a path)."""
    if not result.found:
        return "none"
    close = result.min_clearance < inscribed_radius + resolution - 1e-9
    cuts = result.corner_cuts > 0 or int(result.stats.get("collisions", 0)) > 0
    return "high" if (close or cuts) else "low"


def _planner(name: str, params: dict[str, Any], seed: int = 0) -> Any:
    from trenchbot.plugins.planners.cli import make_planner

    return make_planner(name, params, seed)


def _measure(name: str, scene: Scene, smooth: bool, repeats: int, rrt_seeds: int) -> dict[str, Any]:
    params: dict[str, Any] = {} if name == "forward-astar" else {"smooth": smooth}
    results: list[PlanResult] = []
    times: list[float] = []
    if name == "rrt":
        for seed in range(rrt_seeds):
            planner = _planner(name, params, seed)
            if seed == 0:
                planner.plan(scene.grid, scene.start, scene.goal)  # compile / warm the costmap cache
                planner = _planner(name, params, seed)
            result = planner.plan(scene.grid, scene.start, scene.goal)
            results.append(result)
            times.append(result.time_ms)
    else:
        planner = _planner(name, params)
        planner.plan(scene.grid, scene.start, scene.goal)
        for _ in range(repeats):
            result = planner.plan(scene.grid, scene.start, scene.goal)
            times.append(result.time_ms)
        results.append(result)
    radius = RuntimeContext().robot.inscribed_radius
    found = [r for r in results if r.found]
    risks = [risk_of(r, radius, scene.grid.resolution) for r in found]
    return {
        "runs": len(results),
        "found": len(found),
        "time_ms": float(np.mean(times)),
        "time_ms_median": float(np.median(times)),
        "inflections": float(np.mean([r.inflections for r in found])) if found else math.nan,
        "length_m": float(np.mean([r.length for r in found])) if found else math.nan,
        "corner_cuts": float(np.mean([r.corner_cuts for r in found])) if found else math.nan,
        "min_clearance_m": float(np.min([r.min_clearance for r in found])) if found else math.nan,
        "high_risk_fraction": risks.count("high") / len(risks) if risks else math.nan,
        "risk": "high" if "high" in risks else ("low" if risks else "none"),
        "fallback_used": any(r.fallback_used for r in found),
    }


def run_table1(*, rrt_seeds: int = 30, repeats: int = 20, scene_seed: int = 0, png: Path | None = None,
               source: str = "sim") -> dict[str, Any]:
    """Measure every planner on every scene; returns {"scenes": [...], "rows": [...]}."""
    scenes = table1_scenes(scene_seed, source)
    rows = []
    for name in PLANNERS:
        for index, scene in enumerate(scenes):
            own = _measure(name, scene, smooth=False, repeats=repeats, rrt_seeds=rrt_seeds)
            smoothed = own if name == "forward-astar" else _measure(name, scene, True, repeats, rrt_seeds)
            paper = PAPER[name]
            rows.append({
                "planner": name, "scene": index + 1, "scene_name": scene.name, "own": own, "smoothed": smoothed,
                "paper": {key: values[index] for key, values in paper.items()},
            })
    if png is not None:
        from trenchbot.plugins.planners.drawing import draw_scenes

        draw_scenes(scenes, PLANNERS, png)
    return {
        "scenes": [{"name": s.name, "size_cells": list(s.grid.data.shape), "resolution": s.grid.resolution,
                    "start": [s.start.x, s.start.y], "goal": [s.goal.x, s.goal.y], "debris": len(s.debris)}
                   for s in scenes],
        "source": source, "rrt_seeds": rrt_seeds, "repeats": repeats, "scene_seed": scene_seed, "rows": rows,
    }


def format_table(table: dict[str, Any]) -> str:
    """The table as text: ours beside the paper's, one line per planner and scene."""
    head = (f"{'planner':15s} {'scene':12s} {'time ms':>8s} {'paper':>6s} | {'inflect.':>8s} {'smoothed':>8s} "
            f"{'paper':>5s} | {'risk':>4s} {'sm.':>4s} {'paper':>5s} | {'cuts':>5s} {'clear m':>7s} {'length m':>8s} found")
    lines = [f"scenes ({table['source']}): {', '.join(s['name'] for s in table['scenes'])} "
             f"({table['scenes'][0]['size_cells'][0]}x{table['scenes'][0]['size_cells'][1]} cells at "
             f"{table['scenes'][0]['resolution']} m, start {[round(v, 2) for v in table['scenes'][0]['start']]}, goal {[round(v, 2) for v in table['scenes'][0]['goal']]}); "
             f"RRT over {table['rrt_seeds']} seeds, others {table['repeats']} runs; time = median ms", head, "-" * len(head)]
    for row in table["rows"]:
        own, sm, paper = row["own"], row["smoothed"], row["paper"]
        risk = own["risk"] if row["planner"] != "rrt" else f"{own['high_risk_fraction']:.0%}"
        sm_risk = sm["risk"] if row["planner"] != "rrt" else f"{sm['high_risk_fraction']:.0%}"
        lines.append(
            f"{row['planner']:15s} {str(row['scene']) + ' ' + row['scene_name']:12s} {own['time_ms_median']:8.3f} "
            f"{paper['time_ms']:6.2f} | {own['inflections']:8.1f} {sm['inflections']:8.1f} {paper['inflections']:5d} | "
            f"{risk:>4s} {sm_risk:>4s} {paper['risk']:>5s} | {own['corner_cuts']:5.1f} {own['min_clearance_m']:7.3f} "
            f"{own['length_m']:8.3f} {own['found']}/{own['runs']}"
            + (" (fallback)" if own["fallback_used"] else "")
        )
    lines.append("inflect./risk: the planner's own path; smoothed / sm.: after the shared smoothing step; "
                 "cuts, clear m, length m: own path (RRT: mean cuts, min clearance, mean length over seeds)")
    lines.append("risk: high = corner cut or collision on the costmap, or clearance < inscribed radius + 1 cell; "
                 "RRT: share of seeds with high risk")
    return "\n".join(lines)
