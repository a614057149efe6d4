"""SLAM tasks that go through the SLAM area's own log runner (``trenchbot.plugins.slam.cli.run_log``).

- ``run_slam_file``: one SLAM plugin on one recorded log (CARMEN or bag), scored with the Kümmerle
  relations when the log comes with them (a file group ``{log: ..., relations: ...}``) and with the
  ground truth when the log carries it (a simulator recording).
- ``run_fig13_setting``: one (theta, tau, K) setting, or a baseline plugin, on the simulated rough
  30 m trench recorded by that module's ``record_rough_bag``; the recording is made once per
  (``bag_duration_s``, ``bag_seed``) into the sweep's ``cache/`` folder (under a file lock, so
  parallel workers share it) and replayed by every run. With ``bag`` (a bag folder or file) that
  bag is replayed instead; ``bag_sha256`` (its :func:`bag_digest`, which ``trenchbot eval fig13
  --bag`` passes so that the bag's content enters the run id) is checked before the replay.

Metrics are the runner's figures, flattened: ``relations.*`` (trans_mean_m, rot_mean_deg, ...),
``ground_truth.*`` (ate_m, map_length_error, rpe_trans_m ...), ``slam.*`` (keyframes, failures,
degraded spells), ``wall_time_s``, ``cpu_time_s``.
"""

from __future__ import annotations

import fcntl
from pathlib import Path
from typing import Any

from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_write_text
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


def bag_digest(path: Path) -> str:
    """SHA-256 of a bag: of the file, or of every file of a bag folder (relative names and contents)."""
    import hashlib

    from trenchbot.evaluation.plan import file_sha256

    if path.is_file():
        return file_sha256(path)
    if not path.is_dir():
        raise ConfigError(f"no such bag: {path}", key_path="params.bag")
    digest = hashlib.sha256()
    for item in sorted(p for p in path.rglob("*") if p.is_file()):
        digest.update(f"{item.relative_to(path).as_posix()}\0{file_sha256(item)}\n".encode())
    return digest.hexdigest()


def rough_bag_path(sweep_dir: Path, duration: float, seed: int) -> Path:
    """Where a sweep keeps its recording of the rough 30 m trench (``cache/`` beside its results)."""
    return sweep_dir / "cache" / f"rough-30-{duration:g}s-seed{seed}" / "bag"


def cached_rough_bag(artifact_dir: Path, duration: float, seed: int) -> Path:
    from trenchbot.plugins.slam.cli import record_rough_bag

    bag = rough_bag_path(artifact_dir.parent.parent, duration, seed)
    cache = bag.parent
    cache.parent.mkdir(parents=True, exist_ok=True)
    with open(cache.parent / f"{cache.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (cache / "done").is_file():
            record_rough_bag(bag, duration=duration, seed=seed)
            atomic_write_text(cache / "done", "ok\n")
    return bag


def run_fig13_setting(params: dict[str, Any]) -> dict[str, Any]:
    from trenchbot.plugins.slam.cli import run_log

    slam = str(params.get("slam", "adaptive"))
    if slam != "adaptive" and any(k in params for k in ("theta_deg", "tau_m", "k_failures")):
        raise ConfigError(f"theta/tau/K apply to the adaptive plugin, not {slam!r}", key_path="points")
    if params.get("bag"):
        bag = Path(params["bag"])
        expected = params.get("bag_sha256")
        if expected and bag_digest(bag) != expected:
            raise ConfigError(f"{bag} changed since the sweep was planned (its SHA-256 differs); run the "
                              "command again to plan it anew", key_path="params.bag")
    else:
        seed = params.get("bag_seed", params.get("seed", 0))  # a suite without bag_seed records one bag per seed
        bag = cached_rough_bag(Path(params["artifact_dir"]), float(params.get("bag_duration_s", 160.0)), int(seed))
    return _metrics(run_log(bag, slam=slam, sets=_sets(params), out=None))
