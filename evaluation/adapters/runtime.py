"""``run_profile``: any profile through the runtime, as one sweep run.

It runs the run's resolved profile (the spec's base profile with the axis values applied) and
returns the runtime's summary, flattened: ``status``, ``sim_time_s``, ``ticks`` and every numeric
or boolean figure the plugins reported (``navigation.*`` from the fusion policy, ``slam.*`` from
the SLAM plugin). The run's artifact folder receives the runtime's outputs (resolved profile,
summary.json, recordings of observers that write there).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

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
