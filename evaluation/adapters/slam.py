"""SLAM tasks that go through the SLAM area's own log runner (``trenchbot.plugins.slam.cli.run_log``).

- ``run_slam_file``: one SLAM plugin on one recorded log (CARMEN or bag), scored with the Kümmerle
  relations when the log comes with them (a file group ``{log: ..., relations: ...}``) and with the
  ground truth when the log carries it (a simulator recording).
- ``run_fig13_setting``: one (theta, tau, K) setting, or a baseline plugin, on the simulated rough
  30 m trench recorded by that module's ``record_rough_bag``; the recording is made once per
  (duration, seed) into the sweep's ``cache/`` folder (under a file lock, so parallel workers share
  it) and replayed by every run, as ``trenchbot eval fig13`` does.

Metrics are the runner's figures, flattened: ``relations.*`` (trans_mean_m, rot_mean_deg, ...),
``ground_truth.*`` (ate_m, map_length_error, rpe_trans_m ...), ``slam.*`` (keyframes, failures,
degraded spells), ``wall_time_s``, ``cpu_time_s``.
"""

from __future__ import annotations

import fcntl
from pathlib import Path
from typing import Any

from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.adapters.runtime import flatten


def _metrics(raw: dict[str, Any]) -> dict[str, Any]:
    out = flatten({k: v for k, v in raw.items() if k not in ("slam_metrics", "input", "log", "profile")})
    out.update(flatten(raw.get("slam_metrics") or {}, "slam."))
    return out


def _sets(params: dict[str, Any]) -> list[str]:
    sets = list(params.get("sets", []))
    for key in ("theta_deg", "tau_m", "k_failures"):
        if key in params:
            value = params[key]
            sets.append(f"slam.params.{key}={'null' if value is None else value}")
    return sets


def run_slam_file(params: dict[str, Any]) -> dict[str, Any]:
    from trenchbot.plugins.slam.cli import run_log

    files = params["log"]
    if isinstance(files, dict):
        log, relations = Path(files["log"]), Path(files["relations"]) if files.get("relations") else None
    else:
        log, relations = Path(files), None
    out = Path(params["artifact_dir"])
    out.mkdir(parents=True, exist_ok=True)
    return _metrics(run_log(log, slam=str(params["slam"]), sets=_sets(params), relations=relations, out=out))


def cached_rough_bag(artifact_dir: Path, duration: float, seed: int) -> Path:
    from trenchbot.plugins.slam.cli import record_rough_bag

    cache = artifact_dir.parent.parent / "cache" / f"rough-30-{duration:g}s-seed{seed}"
    cache.parent.mkdir(parents=True, exist_ok=True)
    bag = cache / "bag"
    with open(cache.parent / f"{cache.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (cache / "done").is_file():
            record_rough_bag(bag, duration=duration, seed=seed)
            (cache / "done").write_text("ok\n")
    return bag


def run_fig13_setting(params: dict[str, Any]) -> dict[str, Any]:
    from trenchbot.plugins.slam.cli import run_log

    slam = str(params.get("slam", "adaptive"))
    if slam != "adaptive" and any(k in params for k in ("theta_deg", "tau_m", "k_failures")):
        raise ConfigError(f"theta/tau/K apply to the adaptive plugin, not {slam!r}", key_path="points")
    bag = cached_rough_bag(Path(params["artifact_dir"]), float(params.get("bag_duration_s", 160.0)),
                           int(params.get("bag_seed", 0)))
    return _metrics(run_log(bag, slam=slam, sets=_sets(params), out=None))
