"""Helpers for the inspection tests: a fast loopback mission with a known environment field.

A uniquely named module (not conftest): test folders share one sys.path.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

from inspection_fakes import FieldEnv
from trenchbot.core.profile import validate_profile
from trenchbot.core.registry import PluginRegistry
from trenchbot.core.runtime import Runtime


def inspection_profile(env: dict[str, Any], mission: dict[str, Any], *, duration: float,
                       monitor: dict[str, Any] | None = None, seed: int = 3) -> dict[str, Any]:
    return {
        "name": "inspection-test",
        "clock": "simulated",
        "seed": seed,
        "devices": {
            "chassis": {"type": "loopback-chassis", "params": {"rate_hz": 20}},
            "lidar": {"type": "loopback-lidar", "params": {"beams": 180, "rate_hz": 5}},
            "env": {"type": "test-field-env", "params": env},
        },
        "chassis": "chassis",
        "slam": {"type": "dead-reckoning", "params": {"map_every": 4, "resolution": 0.1}},
        "fusion": {"type": "inspection-mission", "params": mission},
        "observers": {"monitor": {"type": "inspection-monitor", "params": {"report": False, **(monitor or {})}}},
        "mission": {"duration_s": duration, "control_rate_hz": 5},
    }


def registry_with_fakes() -> PluginRegistry:
    registry = PluginRegistry()
    registry.register_classes(FieldEnv, name="inspection-test-fakes")
    return registry


def run_inspection(out: Path, env: dict[str, Any], mission: dict[str, Any], *, duration: float,
                   monitor: dict[str, Any] | None = None) -> Runtime:
    registry = registry_with_fakes()
    profile = validate_profile(inspection_profile(env, mission, duration=duration, monitor=monitor),
                               registry=registry)
    runtime = Runtime(profile, registry=registry, output_dir=out)
    runtime.run()
    return runtime


