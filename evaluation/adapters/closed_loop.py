"""Closed-loop task for the paper's Table 2: one start/goal pair in a simulated channel, one policy.

A trial runs the run's resolved profile (the suite's navigation bench, with the fusion policy the
run's axis chose) in the world ``straight-<channel_m>`` (or ``world``), with

- the prior map: the world's ground-truth occupancy grid of what blocks the robot, exported into
  the run's artifact folder (the paper plans on a map built beforehand; ground truth reaches the
  evaluation code only, never an algorithm's input other than this prior map);
- start and goal from ``pair`` (0..4): start ``margin + 0.1 * pair`` m into the channel with a
  lateral offset ``offsets[pair]``, the goal as far from the far end with the opposite offset;
- the mission ending when the fusion policy reports the mission finished (reached or given up),
  or after ``timeout_s`` (default 25 s per metre of channel).

Metrics: the fusion policy's figures (success, time_s, path_length_m, tracking_error_m, local
planner calls, replans, stops) plus ``sim_time_s`` and ``timed_out``. ``time_s`` and
``path_length_m`` are those of a trial that reached its goal (None otherwise, as in the paper's
table); ``elapsed_s`` and ``travelled_m`` are recorded for every trial.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.adapters.runtime import RunFailed, flatten

DEFAULT_OFFSETS = (0.0, 0.15, -0.15, 0.25, -0.25)


def prior_map(world: str, folder: Path, resolution: float = 0.05) -> Path:
    from trenchbot.core.mapio import save_map
    from trenchbot.sim.gtmap import ground_truth_grid
    from trenchbot.sim.simulator import scene_for
    from trenchbot.sim.world import load_world

    path = folder / "prior_map.yaml"
    save_map(ground_truth_grid(scene_for(load_world(world)), resolution=resolution), path)
    return path


def trial_profile(params: dict[str, Any], map_path: Path) -> dict[str, Any]:
    if "profile" not in params:
        raise ConfigError("the table2 task needs a base profile", key_path="profile")
    channel = float(params["channel_m"])
    pair = int(params.get("pair", 0))
    offsets = list(params.get("offsets", DEFAULT_OFFSETS))
    if not 0 <= pair < len(offsets):
        raise ConfigError(f"pair must be 0..{len(offsets) - 1}, got {pair}", key_path="params.pair")
    margin = float(params.get("margin_m", 0.6)) + 0.1 * pair
    if channel <= 2 * margin:
        raise ConfigError(f"channel of {channel} m is too short for pair {pair}", key_path="params.channel_m")
    start = (margin, offsets[pair], 0.0)
    goal = (channel - margin, -offsets[pair])
    profile = copy.deepcopy(params["profile"])
    sim_id = str(params.get("sim", "sim"))
    sim = profile["devices"][sim_id]["params"]
    sim["world"] = str(params.get("world") or f"straight-{int(channel)}")
    sim["start"] = [start[0], start[1], 0.0]
    fusion = profile["fusion"]["params"]
    fusion["goal"] = [goal[0], goal[1]]
    fusion["map"] = str(map_path)
    fusion["initial_pose"] = [start[0], start[1], start[2]]
    profile["mission"]["duration_s"] = float(params.get("timeout_s") or 25.0 * channel)
    return profile


def run_channel_trial(params: dict[str, Any]) -> dict[str, Any]:
    from trenchbot.core.profile import validate_profile
    from trenchbot.core.runtime import Runtime

    folder = Path(params["artifact_dir"])
    folder.mkdir(parents=True, exist_ok=True)
    channel = float(params["channel_m"])
    world = str(params.get("world") or f"straight-{int(channel)}")
    data = trial_profile(params, prior_map(world, folder))
    runtime = Runtime(validate_profile(data, source=f"table2 run {params['run_id'][:12]}"), output_dir=folder)

    def stop_when_done(elapsed: float, total: float) -> None:
        if getattr(runtime.fusion, "finished", False):
            runtime.request_stop()

    summary = runtime.run(progress=stop_when_done).as_dict()
    if summary.get("status") == "error":
        raise RunFailed(str(summary.get("error")))
    nav = summary.get("navigation") or {}
    metrics = flatten({k: v for k, v in nav.items() if k not in ("goal", "fusion")})
    success = bool(nav.get("success"))
    metrics["success"] = success
    # the paper's time and length are those of trials that reached the goal: not of a timed-out trial
    metrics["elapsed_s"] = metrics.get("time_s")
    metrics["travelled_m"] = metrics.get("path_length_m")
    if not success:
        metrics["time_s"] = None
        metrics["path_length_m"] = None
    metrics["sim_time_s"] = summary.get("sim_time_s")
    metrics["timed_out"] = not bool(nav.get("finished"))
    return metrics
