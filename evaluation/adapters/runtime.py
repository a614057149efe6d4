"""Tasks that run a whole profile through the runtime: closed-loop missions and SLAM on recorded logs.

``run_profile`` runs the run's resolved profile (the spec's base profile with the axis values
applied) and returns the runtime's summary, flattened: ``status``, ``sim_time_s``, ``ticks`` and
every numeric or boolean figure the plugins reported (``navigation.*`` from the fusion policy,
``slam.*`` from the SLAM plugin). The run's artifact folder receives the runtime's outputs
(resolved profile, summary.json, recordings of observers that write there).

``run_slam_log`` replays one CARMEN log into one SLAM plugin and scores the trajectory with the
Kümmerle relations metric (``trenchbot.plugins.slam.evaluation``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import ConfigError, TrenchbotError


class RunFailed(TrenchbotError):
    """The runtime finished the run with status 'error'."""


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, bool) or value is None or isinstance(value, str):
            out[name] = value
        elif isinstance(value, (int, float)):
            out[name] = value if math.isfinite(value) else None
    return out


def _run(profile_data: dict[str, Any], artifact_dir: str, source: str) -> tuple[Any, dict[str, Any]]:
    from trenchbot.core.profile import validate_profile
    from trenchbot.core.runtime import Runtime

    profile = validate_profile(profile_data, source=source)
    runtime = Runtime(profile, output_dir=Path(artifact_dir))
    summary = runtime.run().as_dict()
    if summary.get("status") == "error":
        raise RunFailed(str(summary.get("error")))
    return runtime, summary


def run_profile(params: dict[str, Any]) -> dict[str, Any]:
    if "profile" not in params:
        raise ConfigError("run_profile needs a base profile in the sweep spec", key_path="profile")
    _, summary = _run(params["profile"], params["artifact_dir"], f"run {params['run_id'][:12]}")
    keep = {k: v for k, v in summary.items() if k not in ("messages", "shutdown_errors", "observer_errors",
                                                          "error", "wall_time_s")}
    metrics = flatten(keep)
    metrics["shutdown_errors"] = len(summary.get("shutdown_errors", []))
    return metrics


def run_slam_log(params: dict[str, Any]) -> dict[str, Any]:
    """Parameters: ``slam`` (plugin name), ``slam_params``, ``log`` ({log: .clf, relations: file})."""
    from trenchbot.plugins.slam.evaluation import path_length, read_relations, score_relations

    files = params["log"]
    if not isinstance(files, dict) or "log" not in files:
        raise ConfigError("log must be a file group {log: ..., relations: ...}", key_path="params.log")
    profile = {
        "name": f"slam-{params['slam']}",
        "seed": int(params["seed"]),
        "clock": "simulated",
        "devices": {"log": {"type": "replay-carmen", "params": {"path": files["log"]}}},
        "slam": {"type": params["slam"], "params": dict(params.get("slam_params", {}))},
        "mission": {"duration_s": float(params.get("max_duration_s", 100_000)), "stop_when_finished": True},
    }
    t0 = time.perf_counter()
    runtime, summary = _run(profile, params["artifact_dir"], f"run {params['run_id'][:12]}")
    wall = time.perf_counter() - t0
    device = runtime.context.instances["log"]
    offset = float(getattr(device, "time_offset", 0.0))
    trajectory = runtime.slam.trajectory() if runtime.slam is not None else []
    if not trajectory:
        raise RunFailed("the SLAM plugin returned an empty trajectory")
    stamps = np.array([p.header.stamp for p in trajectory]) + offset
    poses = np.array([[p.pose.x, p.pose.y, p.pose.yaw] for p in trajectory])
    metrics: dict[str, Any] = {"scans": len(trajectory), "path_length_m": path_length(poses[:, :2]),
                               "sim_time_s": summary.get("sim_time_s"), "wall_s": wall}
    if files.get("relations"):
        metrics.update(score_relations(stamps, poses, read_relations(files["relations"])))
    metrics.update(flatten(summary.get("slam", {}) or {}, "slam."))
    return metrics


def run_slam_sim(params: dict[str, Any]) -> dict[str, Any]:
    """SLAM on the simulated trench (Figure 13's parameter study), scored against the ground truth.

    Runs the resolved profile with a ``trajectory-recorder`` observer added, then compares the SLAM
    poses with the simulator's true poses at the same stamps: ATE (m, after SE(2) alignment), RPE per
    metre, and the map length error (estimated / true distance travelled - 1; the paper's
    "shortened map" is a negative value), plus the SLAM plugin's own figures (keyframes, failures,
    degraded events).
    """
    from trenchbot.plugins.slam.evaluation import ate, path_length, rpe_per_metre

    if "profile" not in params:
        raise ConfigError("run_slam_sim needs a base profile in the sweep spec", key_path="profile")
    profile = dict(params["profile"])
    observers = dict(profile.get("observers") or {})
    observers["trajectories"] = {"type": "trajectory-recorder", "params": {"estimate_source": "slam"}}
    profile["observers"] = observers
    t0 = time.perf_counter()
    runtime, summary = _run(profile, params["artifact_dir"], f"run {params['run_id'][:12]}")
    wall = time.perf_counter() - t0
    truth, est = runtime.context.instances["trajectories"].arrays()
    if len(truth) < 2 or len(est) < 2:
        raise RunFailed(f"too few poses to score: {len(truth)} true, {len(est)} estimated")
    order = np.argsort(truth[:, 0])
    truth = truth[order]
    yaw = np.unwrap(truth[:, 4])
    at = est[:, 0]
    inside = (at >= truth[0, 0]) & (at <= truth[-1, 0])
    est = est[inside]
    gt = np.column_stack([np.interp(est[:, 0], truth[:, 0], truth[:, c]) for c in (1, 2)]
                         + [np.interp(est[:, 0], truth[:, 0], yaw)])
    e = est[:, [1, 2, 4]]
    true_len = path_length(gt[:, :2])
    metrics: dict[str, Any] = {
        "poses": len(e),
        "ate_m": ate(e[:, :2], gt[:, :2]),
        "true_length_m": true_len,
        "length_error": path_length(e[:, :2]) / true_len - 1.0 if true_len > 0 else None,
        "sim_time_s": summary.get("sim_time_s"),
        "wall_s": wall,
    }
    metrics.update(rpe_per_metre(e, gt, float(params.get("rpe_delta_m", 1.0))))
    metrics.update(flatten(summary.get("slam", {}) or {}, "slam."))
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in metrics.items()}
