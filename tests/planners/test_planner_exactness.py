"""A* and Dijkstra return the MovingAI optimum with legal paths; forward A* is legal and corner-free.

Every query of the small maps, a seeded sample of the 512 x 512 maps (the full check is
``trenchbot eval movingai``; its result is in docs/planners.md).
"""

from __future__ import annotations

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.plugins.planners.astar import AStarPlanner
from trenchbot.plugins.planners.dijkstra import DijkstraPlanner
from trenchbot.plugins.planners.forward_astar import ForwardAStarPlanner
from trenchbot.plugins.planners.improved_astar import ImprovedAStarPlanner
from trenchbot.plugins.planners.scenarios import map_for_scen, run_scenario

SMALL = [
    "arena.map.scen", "den312d.map.scen", "empty-32-32-even-1.scen", "maze-32-32-2-random-1.scen",
    "maze-32-32-4-random-1.scen", "random-32-32-10-random-1.scen", "random-32-32-20-random-1.scen",
    "random-64-64-10-random-1.scen", "room-32-32-4-random-1.scen", "room-64-64-8-random-1.scen",
    "maze-128-128-1-random-1.scen",
]
LARGE = ["maze512-1-0.map.scen", "random512-10-0.map.scen", "8room_000.map.scen"]


def planner(cls, **params):
    p = cls(params, context=RuntimeContext())
    p.setup()
    return p


def check_exact(summary):
    data = summary.as_dict()
    assert data["found"] == data["queries"] > 0, data["failures"]
    assert data["illegal"] == 0, data["failures"]
    assert data["optimal_matches"] == data["queries"], f"max rel error {data['max_rel_error']}"
    assert data["max_rel_error"] <= 1e-5
    assert data["corner_cuts"] == 0


@pytest.mark.parametrize("scen", SMALL)
def test_astar_every_query_of_small_maps(movingai, scen):
    path = movingai / "scen" / scen
    check_exact(run_scenario(planner(AStarPlanner), map_for_scen(path), path))


@pytest.mark.parametrize("scen", SMALL[:6])
def test_dijkstra_every_query_of_small_maps(movingai, scen):
    path = movingai / "scen" / scen
    check_exact(run_scenario(planner(DijkstraPlanner), map_for_scen(path), path))


@pytest.mark.parametrize("scen", LARGE)
def test_astar_and_dijkstra_sample_of_512_maps(movingai, scen):
    path = movingai / "scen" / scen
    check_exact(run_scenario(planner(AStarPlanner), map_for_scen(path), path, sample=150, seed=7))
    check_exact(run_scenario(planner(DijkstraPlanner), map_for_scen(path), path, sample=12, seed=8))


@pytest.mark.parametrize("scen", ["den312d.map.scen", "room-64-64-8-random-1.scen", "random512-10-0.map.scen"])
def test_forward_astar_legal_and_corner_free(movingai, scen):
    path = movingai / "scen" / scen
    summary = run_scenario(planner(ForwardAStarPlanner), map_for_scen(path), path, sample=60, seed=3).as_dict()
    assert summary["found"] == summary["queries"]
    assert summary["illegal"] == 0, summary["failures"]
    assert summary["corner_cuts"] == 0
    assert summary["length_ratio_mean"] >= 0.9  # smoothed any-angle paths may beat the octile optimum
    assert summary["length_ratio_max"] < 1.6


def test_improved_astar_cuts_corners_that_astar_does_not(movingai):
    path = movingai / "scen" / "den312d.map.scen"
    improved = run_scenario(planner(ImprovedAStarPlanner), map_for_scen(path), path).as_dict()
    assert improved["corner_cuts"] > 0
    # the cut diagonals break the MovingAI rule, and the checker says so
    assert improved["illegal"] > 0
    assert all("cuts an obstacle corner" in f for f in improved["failures"])
