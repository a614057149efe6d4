"""The paper's Table 1: forward A* against improved A*, RRT and Dijkstra on three trench scenes.

The measurement is the evaluation harness's ``table1`` suite (``evaluation/suites/table1.yaml``,
one run per planner, scene and seed by ``trenchbot.evaluation.adapters.planners.run_table1_cell``);
``trenchbot eval table1`` runs it through :func:`run_table1_suite` and turns its results into this
module's table. Per planner and scene: planning time (search + post-processing, costmap excluded;
each run's median over ``repeats`` timed plans after one warm-up), inflection points of the
planner's own path and of the same path after the shared smoothing step, and the collision risk.
The risk rule (ours; the paper gives only low/high): **high** when a path segment cuts an obstacle
corner or enters an obstacle of the costmap, or when the path comes closer to a real obstacle than
the inscribed radius plus one cell; else **low**.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from trenchbot.core import jsonout
from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_write_text
from trenchbot.core.kinds import PlanResult
from trenchbot.plugins.planners.scenes import Scene, table1_scenes

if TYPE_CHECKING:
    from trenchbot.evaluation.runner import SweepOutcome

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


SUITE = "suite:table1"
DEFAULT_OUT = Path("runs") / "eval" / "table1"


def suite_overrides(*, seeds: int, repeats: int, scene_seed: int, source: str) -> list[str]:
    """The ``trenchbot eval table1`` options as overrides of the ``table1`` suite."""
    if source not in ("sim", "grid"):
        raise ConfigError(f"--scenes must be sim or grid, got {source!r}", key_path="--scenes")
    return [f"seeds.count={seeds}", f"params.repeats={repeats}", f"params.scene_seed={scene_seed}",
            f"params.scenes={source}"]


def run_table1_suite(out: Path = DEFAULT_OUT, *, seeds: int = 10, repeats: int = 5, scene_seed: int = 0,
                     source: str = "sim", workers: int | None = None, quiet: bool = False,
                     png: Path | None = None) -> tuple[SweepOutcome, dict[str, Any] | None]:
    """``trenchbot eval table1``: the ``table1`` suite into ``out`` (resumable), then ``out/table1.md``
    (the table as text, ours beside the paper's) and ``out/table1.json`` (the same as data) built from
    the suite's results. Returns the sweep's outcome and the table (None when interrupted).
    """
    from trenchbot.evaluation.cli import run_suite

    sets = suite_overrides(seeds=seeds, repeats=repeats, scene_seed=scene_seed, source=source)
    outcome, _ = run_suite(SUITE, out=out, workers=workers, overrides=sets, quiet=quiet)
    if outcome.interrupted:
        return outcome, None
    scenes = table1_scenes(scene_seed, source)
    table = table_from_sweep(out, scenes, source=source, seeds=seeds, repeats=repeats, scene_seed=scene_seed)
    atomic_write_text(out / "table1.json", jsonout.dumps(table, indent=2, default=float) + "\n")
    atomic_write_text(out / "table1.md", "```\n" + format_table(table) + "\n```\n")
    if png is not None:
        from trenchbot.plugins.planners.drawing import draw_scenes

        draw_scenes(scenes, PLANNERS, png)
    return outcome, table


def _values(results: list[dict[str, Any]], key: str) -> list[float]:
    return [float(r[key]) for r in results if r.get(key) is not None]


def _summary(results: list[dict[str, Any]], planned: int, failed: int, suffix: str = "") -> dict[str, Any]:
    """One planner on one scene over its runs (seeds): what the table shows."""
    found = [r for r in results if r.get(f"found{suffix}")]
    risks = [bool(r[f"high_risk{suffix}"]) for r in found if r.get(f"high_risk{suffix}") is not None]
    clearances = _values(found, f"min_clearance_m{suffix}")
    out: dict[str, Any] = {
        "runs": planned,
        "finished": len(results),
        "failed": failed,
        "found": len(found),
        "inflections": float(np.mean(_values(found, f"inflections{suffix}"))) if found else math.nan,
        "length_m": float(np.mean(_values(found, f"length_m{suffix}"))) if found else math.nan,
        "corner_cuts": float(np.mean(_values(found, f"corner_cuts{suffix}"))) if found else math.nan,
        "min_clearance_m": float(np.min(clearances)) if clearances else math.nan,
        "high_risk_fraction": sum(risks) / len(risks) if risks else math.nan,
        "risk": "high" if any(risks) else ("low" if risks else "none"),
    }
    if not suffix:
        times = _values(results, "time_ms")
        out["time_ms"] = float(np.mean(times)) if times else math.nan
        out["time_ms_median"] = float(np.median(times)) if times else math.nan
        out["fallback_used"] = any(bool(r.get("fallback_used")) for r in found)
    return out


def table_from_sweep(sweep_dir: Path, scenes: list[Scene], *, source: str, seeds: int, repeats: int,
                     scene_seed: int) -> dict[str, Any]:
    """The table from a ``table1`` sweep folder: per planner and scene, its runs pooled over the seeds.

    Time: each run's median over its timed repeats, then the mean (``time_ms``) and the median
    (``time_ms_median``) of those over the seeds; inflections, length and cuts: means over the
    runs that found a path; clearance: the minimum; risk: the share of runs with high risk.
    Failed and unfinished runs are counted, not dropped.
    """
    from trenchbot.evaluation.store import ResultStore

    store = ResultStore(sweep_dir)
    groups: dict[tuple[str, int], dict[str, Any]] = {}
    for run in store.read_manifest()["runs"]:
        key = (str(run["point"]["planner"]), int(run["point"]["scene"]))
        group = groups.setdefault(key, {"planned": 0, "failed": 0, "results": []})
        group["planned"] += 1
        result = store.read_result(run["run_id"])
        if result is not None:
            group["results"].append(result["metrics"])
        elif store.has_error(run["run_id"]):
            group["failed"] += 1
    order = {name: i for i, name in enumerate(PLANNERS)}
    rows = []
    for (name, index), group in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], len(order)), kv[0])):
        own = _summary(group["results"], group["planned"], group["failed"])
        smoothed = _summary(group["results"], group["planned"], group["failed"], "_smoothed")
        paper = PAPER.get(name, {})
        rows.append({
            "planner": name, "scene": index, "scene_name": scenes[index - 1].name, "own": own, "smoothed": smoothed,
            "paper": {key: values[index - 1] for key, values in paper.items()},
        })
    return {
        "scenes": [{"name": s.name, "size_cells": list(s.grid.data.shape), "resolution": s.grid.resolution,
                    "start": [s.start.x, s.start.y], "goal": [s.goal.x, s.goal.y], "debris": len(s.debris)}
                   for s in scenes],
        "source": source, "seeds": seeds, "repeats": repeats, "scene_seed": scene_seed, "rows": rows,
    }


def _paper(paper: dict[str, Any], key: str, fmt: str) -> str:
    """The paper's figure formatted, or a dash of the same width (a planner the paper did not run)."""
    if key in paper:
        return format(paper[key], fmt)
    width = int("".join(ch for ch in fmt if ch.isdigit()) or 1)
    return "-".rjust(width)


def format_table(table: dict[str, Any]) -> str:
    """The table as text: ours beside the paper's, one line per planner and scene."""
    head = (f"{'planner':15s} {'scene':12s} {'time ms':>8s} {'paper':>6s} | {'inflect.':>8s} {'smoothed':>8s} "
            f"{'paper':>5s} | {'risk':>4s} {'sm.':>4s} {'paper':>5s} | {'cuts':>5s} {'clear m':>7s} {'length m':>8s} found")
    lines = [f"scenes ({table['source']}): {', '.join(s['name'] for s in table['scenes'])} "
             f"({table['scenes'][0]['size_cells'][0]}x{table['scenes'][0]['size_cells'][1]} cells at "
             f"{table['scenes'][0]['resolution']} m, start {[round(v, 2) for v in table['scenes'][0]['start']]}, goal {[round(v, 2) for v in table['scenes'][0]['goal']]}); "
             f"{table['seeds']} seeds x {table['repeats']} timed plans per planner and scene; "
             "time = median ms over the seeds of each run's median", head, "-" * len(head)]
    for row in table["rows"]:
        own, sm, paper = row["own"], row["smoothed"], row["paper"]
        risk = own["risk"] if row["planner"] != "rrt" else f"{own['high_risk_fraction']:.0%}"
        sm_risk = sm["risk"] if row["planner"] != "rrt" else f"{sm['high_risk_fraction']:.0%}"
        lines.append(
            f"{row['planner']:15s} {str(row['scene']) + ' ' + row['scene_name']:12s} {own['time_ms_median']:8.3f} "
            f"{_paper(paper, 'time_ms', '6.2f')} | {own['inflections']:8.1f} {sm['inflections']:8.1f} "
            f"{_paper(paper, 'inflections', '5d')} | {risk:>4s} {sm_risk:>4s} {_paper(paper, 'risk', '>5s')} | "
            f"{own['corner_cuts']:5.1f} {own['min_clearance_m']:7.3f} "
            f"{own['length_m']:8.3f} {own['found']}/{own['runs']}"
            + (" (fallback)" if own["fallback_used"] else "")
            + (f" ({own['failed']} failed)" if own["failed"] else "")
            + (f" ({own['runs'] - own['finished'] - own['failed']} not run)"
               if own["runs"] - own["finished"] - own["failed"] else "")
        )
    lines.append("inflect./risk: the planner's own path; smoothed / sm.: after the shared smoothing step; "
                 "cuts, clear m, length m: own path (means over the seeds, clearance their minimum); "
                 "found: runs with a path / runs")
    lines.append("risk: high = corner cut or collision on the costmap, or clearance < inscribed radius + 1 cell; "
                 "RRT: share of seeds with high risk")
    return "\n".join(lines)
