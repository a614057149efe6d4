"""Table 2 task: one case of the controllers area's Table 2 experiment (``trenchbot.plugins.controllers.table2``).

The case (world with its seeded dynamic obstacle, prior map, start and goal, mission length) is
built by that module's own ``make_cases`` and run by its ``run_case``, so the suite and
``trenchbot eval table2`` run the same experiment. Parameters: ``channel_m`` (10, 20, 30),
``pair`` (0..), ``fusion`` (traditional | proposed), ``scene_seed`` (the seed of the pairs and
obstacles, the command's ``--seed``), ``seed`` (the repeat: sensor noise and slip), ``profile``
(the spec's base profile, resolved by the harness so that its content enters the run id; the case
loads it by name, default ``bench-nav``) and ``overrides`` (profile overrides for the run, e.g.
``mission.duration_s=5`` to cut missions short).

Metrics: the case's row (ground-truth figures of the ``nav-monitor`` observer): success,
time_s and path_length_m (of trials that reached the goal; None otherwise, as the paper's table
counts arrivals), collisions, min_clearance_m, tracking errors, the true goal error, the path
excess (length minus the start-to-stop chord), local planner calls, replans, plus elapsed_s /
travelled_m for every trial.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.adapters.runtime import RunFailed

ROW_METRICS = ("time_s", "path_length_m", "collisions", "min_clearance_m", "tracking_error_m",
               "tracking_error_max_m", "goal_error_m", "path_excess_m", "local_planner_calls", "replans")


def table2_case(params: dict[str, Any]) -> Any:
    from trenchbot.plugins.controllers.table2 import make_cases

    channel = int(params["channel_m"])
    pair = int(params["pair"])
    repeat = int(params["seed"])
    fusion = str(params["fusion"])
    profile = params.get("profile", "bench-nav")
    profile_name = str(profile["name"]) if isinstance(profile, dict) else str(profile)
    cases = make_cases(pairs=pair + 1, repeats=repeat + 1, channels=[channel], fusions=[fusion],
                       seed=int(params.get("scene_seed", 0)), profile=profile_name,
                       overrides=list(params.get("overrides", [])))
    for case in cases:
        if case.pair == pair and case.repeat == repeat:
            return case
    raise ConfigError(f"no case for pair {pair}, repeat {repeat}", key_path="params")


def run_table2_case(params: dict[str, Any]) -> dict[str, Any]:
    from trenchbot.plugins.controllers.table2 import run_case, succeeded

    row = run_case(table2_case(params), Path(params["artifact_dir"]))
    if row.get("status") == "error":
        raise RunFailed(str(row.get("error")))
    success = succeeded(row)
    metrics: dict[str, Any] = {key: row.get(key) for key in ROW_METRICS}
    metrics["success"] = success
    metrics["elapsed_s"] = metrics["time_s"]
    metrics["travelled_m"] = metrics["path_length_m"]
    if not success:  # the paper's time and length are those of arrivals
        metrics["time_s"] = None
        metrics["path_length_m"] = None
    metrics["status"] = row.get("status")
    metrics["failure"] = str(row.get("error") or "")
    return metrics
