"""The example outside plugin package installs through its entry point and is selected by a profile."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest
from trenchbot.core.kinds import Planner
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.core.plugin import PluginKind

pytestmark = pytest.mark.skipif(
    not any(d.metadata["Name"] == "trenchbot-example-plugin" for d in importlib.metadata.distributions()),
    reason="example plugin not installed: pip install -e tests/example_plugin",
)


def test_profile_selects_the_outside_planner_and_observer(trenchbot_registry, make_runtime):
    profile = {
        "name": "outside",
        "extends": None,
        "devices": {
            "chassis": {"type": "loopback-chassis"},
            "lidar": {"type": "loopback-lidar"},
        },
        "chassis": "chassis",
        "slam": {"type": "dead-reckoning"},
        "planner": {"type": "greedy-best-first", "params": {"max_expansions": 5000}},
        "observers": {"counter": {"type": "message-counter"}},
        "mission": {"duration_s": 2.0},
    }
    profile.pop("extends")
    runtime = make_runtime(profile)
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    counter = runtime.instances["counter"]
    assert counter.counts["lidar:LaserScan"] == 20
    assert counter.ended["status"] == "completed"
    planner = runtime.instances["planner"]
    assert isinstance(planner, Planner) and type(planner).__module__ == "trenchbot_example"


def test_outside_planner_plans_around_a_wall(trenchbot_registry):
    cls = trenchbot_registry.get(PluginKind.PLANNER, "greedy-best-first")
    grid = np.zeros((20, 20), dtype=np.int8)
    grid[5:20, 10] = 100
    planner = cls({})
    result = planner.plan(OccupancyGrid(0.1, Pose2D(), grid), Pose2D(0.55, 1.55), Pose2D(1.55, 1.55))
    assert result.found
    assert not any(grid[r, c] for r, c in result.cells)
    assert result.cells[:, 0].min() < 5  # went round the wall's end
