"""A path that passes an obstacle keeps clearance_m (0.10 m) from it where the channel leaves room.

The worlds are generated here: a 0.30 m high box (the LIDAR sees it) against one wall or the other,
leaving 0.6 m beside it for the 0.30 m wide robot (room for 0.10 m on both sides, 0.15 m centred)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.plugins.controllers.navigation import grow_obstacles

from .scripted import nav_profile, run_mission
from .test_fusion import APPEARS
from .test_overhead_obstacles import _world, run_nav


def test_grow_obstacles_marks_the_cells_within_the_margin() -> None:
    data = np.zeros((21, 21), dtype=np.int8)
    data[10, 10] = 100
    data[0, :3] = -1
    grid = OccupancyGrid(0.05, Pose2D(), data)
    grown = grow_obstacles(grid, 0.10)
    occupied = grown.data >= 65
    assert occupied[10, 8:13].all() and occupied[8:13, 10].all()
    assert not occupied[10, 7] and not occupied[10, 13] and not occupied[8, 8]  # 2.83 cells away
    assert (grown.data[0, :3] == -1).all()  # unknown stays unknown
    assert grow_obstacles(grid, 0.02) is grid  # under half a cell: nothing to grow
    assert grow_obstacles(OccupancyGrid(0.05, Pose2D(), np.zeros((5, 5), dtype=np.int8)), 0.1).data.max() == 0


def _box_world(tmp_path: Path, side: float, free: float) -> str:
    """A 0.30 m high box, 0.4 m long, against the left (side 1) or right (-1) wall, ``free`` m left beside it."""
    width = 1.2 - free
    box: dict[str, Any] = {"type": "box", "at": 4.0, "offset": side * (0.6 - width / 2), "size": [0.4, width, 0.3]}
    brackets = {"spacing": 1.0, "start": 0.5, "heights": [0.6, 0.9, 1.2], "depth": 0.2}  # above the robot
    return _world(tmp_path, f"box-{side:+.0f}-{free}", obstacles=[box], brackets=brackets)


# The navigation's and DWA's clearance_m and the proposed policy's clearance_horizon_s are off by default (with
# DWA's and the horizon on, a box that slides onto the path in the loopback corridor, test_fusion, is never
# passed: DWA stands still beside it); these runs switch them on
CLEARANCE = ("controllers.dwa.params.clearance_m=0.1", "fusion.params.clearance_horizon_s=1.0",
             "fusion.params.clearance_m=0.1")


@pytest.mark.parametrize("side", [-1.0, pytest.param(1.0, marks=pytest.mark.slow)])
def test_a_box_leaving_room_is_passed_with_clearance_m(side: float, tmp_path: Path) -> None:
    summary = run_nav(_box_world(tmp_path, side, 0.6), 7.0, tmp_path / "run", *CLEARANCE)
    assert summary["navigation"]["success"] is True
    assert summary["collisions"] == 0
    assert summary["min_clearance_m"] >= 0.10  # ground truth, walls included


def test_clearance_m_takes_no_long_way_round_a_gap_too_narrow_for_it() -> None:
    # a box that appears on the path leaves a gap the grown map closes: its plan goes round through the
    # unknown space outside the corridor (45 m against 4.6 m); the plan on the map itself is taken instead
    profile = nav_profile("proposed", goal=8.0, **APPEARS,
                          extra={"fusion": {"type": "proposed", "params": {"goal": [8.0, 0.0], "clearance_m": 0.1}}})
    _runtime, summary, truth = run_mission(profile)
    nav = summary["navigation"]
    assert nav["success"], nav
    assert nav["replans"] >= 1  # the replan with the box in the map is the one that met the closed gap
    assert truth["travelled"] < 8.5
    assert truth["min_clearance"] > 0.0


@pytest.mark.slow
def test_without_clearance_m_the_box_is_passed_nearer(tmp_path: Path) -> None:
    summary = run_nav(_box_world(tmp_path, 1.0, 0.6), 7.0, tmp_path / "run", "fusion.params.clearance_m=0",
                      "controllers.dwa.params.clearance_m=0")
    assert summary["navigation"]["success"] is True
    assert summary["min_clearance_m"] < 0.07
