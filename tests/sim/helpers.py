"""Small worlds for the simulator tests (built in memory; 10 m or less so that they build fast)."""

from __future__ import annotations

from typing import Any

from trenchbot.sim.world import World, world_from_dict


def flat_world(length: float = 10.0, *, brackets: bool = False, **extra: Any) -> World:
    """A straight trench with a perfectly flat floor (no roughness), optionally with extras."""
    data: dict[str, Any] = {
        "name": "flat",
        "trench": {"width": 1.2, "depth": 1.5, "sections": [{"type": "straight", "length": length}]},
        "floor": {"roughness": {"amplitude": 0.0, "correlation": 0.3}},
        "brackets": {"enabled": brackets},
        "start": [1.0, 0.0, 0.0],
    }
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return world_from_dict(data)
