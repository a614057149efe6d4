"""Planner plugins: bad input, fallbacks, smoothing, costmap, RRT seeding, the metric plan() API."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest
from planner_support import grid_from
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import GoalOccupied, OutOfBounds, PlanningError, StartOccupied
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.plugins.planners.astar import AStarPlanner
from trenchbot.plugins.planners.costmap import INSCRIBED, LETHAL, NO_INFORMATION, build_costmap
from trenchbot.plugins.planners.dijkstra import DijkstraPlanner
from trenchbot.plugins.planners.forward_astar import ForwardAStarPlanner
from trenchbot.plugins.planners.geometry import inflection_count, segment_status
from trenchbot.plugins.planners.improved_astar import ImprovedAStarPlanner
from trenchbot.plugins.planners.postprocess import smooth_path
from trenchbot.plugins.planners.rrt import RRTPlanner
from trenchbot.plugins.planners.scenarios import cell_path_problem

ALL = [DijkstraPlanner, AStarPlanner, ImprovedAStarPlanner, ForwardAStarPlanner, RRTPlanner]


def make(cls, run_seed=0, **params):
    p = cls(params, context=RuntimeContext(seed=run_seed), instance_id=cls.name)
    p.setup()
    return p


WALLED = grid_from("""
.........
.........
####.####
.........
.........
""")


@pytest.mark.parametrize("cls", ALL)
def test_lifecycle_with_defaults(cls):
    p = cls({}, context=RuntimeContext())
    p.configure()
    p.activate()
    p.deactivate()
    p.close()
    p.close()


@pytest.mark.parametrize("cls", ALL)
def test_bad_cells_are_typed_errors(cls):
    p = make(cls)
    with pytest.raises(OutOfBounds, match=r"start cell \(row -1"):
        p.plan_cells(WALLED, (-1, 0), (4, 4))
    with pytest.raises(OutOfBounds, match=r"goal cell .* outside the 5 x 9 grid"):
        p.plan_cells(WALLED, (0, 0), (4, 9))
    with pytest.raises(StartOccupied):
        p.plan_cells(WALLED, (2, 0), (4, 4))
    with pytest.raises(GoalOccupied):
        p.plan_cells(WALLED, (0, 0), (2, 8))
    with pytest.raises(PlanningError, match="2-D"):
        p.plan_cells(np.zeros(5, dtype=bool), (0,), (1,))


@pytest.mark.parametrize("cls", ALL)
def test_unreachable_goal_is_found_false_with_reason(cls):
    sealed = WALLED.copy()
    sealed[2, 4] = True
    t0 = time.perf_counter()
    result = make(cls, max_iterations=3000).plan_cells(sealed, (0, 0), (4, 8)) if cls is RRTPlanner else \
        make(cls).plan_cells(sealed, (0, 0), (4, 8))
    assert time.perf_counter() - t0 < 5
    assert not result.found
    assert result.reason
    assert result.path is None and len(result.cells) == 0


@pytest.mark.parametrize("cls", ALL)
def test_every_planner_solves_and_start_equals_goal(cls):
    p = make(cls)
    result = p.plan_cells(WALLED, (0, 0), (4, 8))
    assert result.found
    assert tuple(result.cells[0]) == (0, 0) and tuple(result.cells[-1]) == (4, 8)
    same = p.plan_cells(WALLED, (1, 1), (1, 1))
    assert same.found and same.length == 0.0 and same.inflections == 0


@pytest.mark.parametrize("cls", [DijkstraPlanner, AStarPlanner])
def test_optimal_planners_on_the_gap_map(cls):
    result = make(cls).plan_cells(WALLED, (0, 0), (4, 8))
    # the gap (2, 4) can only be entered and left straight (diagonals would cut the wall's corners):
    # (0,0) -> (1,4): 3 + sqrt2, (1,4) -> (3,4): 2, (3,4) -> (4,8): 3 + sqrt2
    assert math.isclose(result.length, 8 + 2 * math.sqrt(2), rel_tol=1e-9)
    assert cell_path_problem(WALLED, result.cells, (0, 0), (4, 8)) == ""


def test_no_corner_cutting_through_a_diagonal_gap():
    # the only way through is a diagonal between two obstacles: forbidden, so unreachable
    grid = grid_from("""
    ..#
    .#.
    #..
    """)
    for cls in (AStarPlanner, DijkstraPlanner, ForwardAStarPlanner):
        assert not make(cls).plan_cells(grid, (0, 0), (2, 2)).found


def test_improved_astar_cuts_the_vertex_astar_goes_round():
    grid = grid_from("""
    .....
    .....
    ..#..
    .....
    """)
    astar = make(AStarPlanner).plan_cells(grid, (1, 0), (3, 3))
    improved = make(ImprovedAStarPlanner).plan_cells(grid, (1, 0), (3, 3))
    assert astar.corner_cuts == 0
    assert improved.corner_cuts >= 1
    assert improved.length < astar.length
    assert cell_path_problem(grid, improved.cells, (1, 0), (3, 3)).endswith("cuts an obstacle corner")


def test_forward_astar_falls_back_where_a_u_turn_is_needed():
    # the goal sits behind the start: the only way leads away from it first
    grid = grid_from("""
    ..........
    .########.
    .#......#.
    .#.####.#.
    .#.#..#.#.
    .#.#..#.#.
    ...#......
    """)
    start, goal = (4, 4), (4, 2)
    p = make(ForwardAStarPlanner, risk_margin_cells=0)
    result = p.plan_cells(grid, start, goal)
    assert result.found and result.fallback_used
    assert "fell back" in result.reason
    assert result.stats["stages_tried"][0] == "forward"
    assert cell_path_problem(grid, result.cells, start, goal) == ""
    strict = make(ForwardAStarPlanner, risk_margin_cells=0, fallback=False).plan_cells(grid, start, goal)
    assert not strict.found and "forward" in strict.reason


def test_forward_astar_keeps_its_margin_and_expands_less():
    grid = np.zeros((60, 60), dtype=bool)
    grid[10:50, 28:32] = True
    fwd = make(ForwardAStarPlanner).plan_cells(grid, (30, 2), (30, 57))
    astar = make(AStarPlanner).plan_cells(grid, (30, 2), (30, 57))
    assert fwd.found and not fwd.fallback_used
    assert fwd.corner_cuts == 0 and fwd.stats["collisions"] == 0
    assert fwd.min_clearance >= math.sqrt(2) - 1e-9  # never next to an obstacle
    assert astar.min_clearance == 1.0
    assert fwd.inflections <= 3
    assert fwd.expanded < astar.expanded


def test_segment_status_is_exact():
    grid = grid_from("""
    .#.
    #..
    ...
    """)
    assert segment_status(grid, 0, 0, 1, 1) == 1  # diagonal between two obstacles: corner
    assert segment_status(grid, 2, 0, 0, 2) == 1  # through the vertex beside (1, 0): touches its corner
    assert segment_status(grid, 1, 2, 2, 1) == 0  # diagonal with both side cells free
    assert segment_status(grid, 0, 2, 1, 0) == 2  # passes through the obstacle at (0, 1) or (1, 0)
    assert segment_status(grid, 2, 0, 2, 2) == 0


def test_smoothing_straightens_and_respects_corners():
    free = np.zeros((12, 12), dtype=bool)
    staircase = np.array([(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2), (3, 3), (4, 3), (4, 4), (5, 4)])
    out = smooth_path(staircase, free)
    assert out.tolist() == [[0, 0], [5, 4]]
    assert inflection_count(out) == 0
    # a blocker whose corner the straight line would touch keeps a vertex
    blocked = free.copy()
    blocked[1, 2] = True
    path = np.array([(0, 0), (0, 1), (1, 1), (2, 1), (2, 2), (2, 3), (2, 4)])
    out = smooth_path(path, blocked)
    for a, b in itertools.pairwise(out):
        assert segment_status(blocked, *a, *b) == 0


def test_cost_weight_moves_the_path_from_the_walls():
    data = np.zeros((40, 80), dtype=np.int8)
    data[15:25, 38:42] = 100  # a block between start and goal
    grid = OccupancyGrid(0.05, Pose2D(), data)
    start, goal = Pose2D(0.5, 1.0), Pose2D(3.5, 1.0)
    plain = make(AStarPlanner, inscribed_radius=0.1).plan(grid, start, goal)
    weighted = make(AStarPlanner, inscribed_radius=0.1, cost_weight=5.0).plan(grid, start, goal)
    assert plain.found and weighted.found
    assert weighted.min_clearance > plain.min_clearance + 0.05
    assert weighted.length > plain.length


def test_costmap_follows_nav2():
    data = np.zeros((21, 21), dtype=np.int8)
    data[10, 10] = 100
    data[0, 0] = -1
    grid = OccupancyGrid(0.05, Pose2D(), data)
    cm = build_costmap(grid, inscribed_radius=0.15, inflation_radius=0.4, cost_scaling_factor=3.0)
    assert cm.cost[10, 10] == LETHAL
    assert cm.cost[10, 13] == INSCRIBED  # 0.15 m away: on the inscribed radius
    assert cm.cost[10, 14] == int(252 * math.exp(-3.0 * (0.20 - 0.15)))
    assert cm.cost[10, 19] == 0  # 0.45 m: beyond the inflation radius
    assert cm.cost[0, 0] == NO_INFORMATION and cm.blocked[0, 0]
    free_unknown = build_costmap(grid, inscribed_radius=0.15, unknown="free")
    assert not free_unknown.blocked[0, 0]
    lethal_unknown = build_costmap(grid, inscribed_radius=0.15, unknown="lethal")
    assert lethal_unknown.cost[0, 0] == LETHAL and lethal_unknown.cost[0, 2] == INSCRIBED


def test_plan_in_metres_on_an_occupancy_grid():
    data = np.zeros((30, 60), dtype=np.int8)  # 1.5 m x 3 m at 5 cm
    data[:, 0] = data[:, -1] = data[0, :] = data[-1, :] = 100
    data[0:20, 30] = 100
    grid = OccupancyGrid(0.05, Pose2D(-1.0, 2.0, 0.0), data, frame_id="map", stamp=4.0)
    p = make(ForwardAStarPlanner)
    result = p.plan(grid, Pose2D(-0.5, 2.5), Pose2D(1.5, 2.5))
    assert result.found
    assert result.path is not None and result.path.header.frame_id == "map"
    np.testing.assert_allclose(result.path.points[0], (-0.475, 2.525))
    np.testing.assert_allclose(result.path.points[-1], (1.525, 2.525))
    assert result.min_clearance > p.context.robot.inscribed_radius
    assert math.isclose(result.length, result.path.length, rel_tol=1e-9)
    assert "costmap_ms" in result.stats
    with pytest.raises(StartOccupied, match="inscribed radius"):
        p.plan(grid, Pose2D(-0.92, 2.5), Pose2D(1.5, 2.5))
    with pytest.raises(GoalOccupied, match="an obstacle"):
        p.plan(grid, Pose2D(-0.5, 2.5), Pose2D(0.52, 2.1))
    with pytest.raises(OutOfBounds, match=r"outside the map \[-1.000, 2.000\]"):
        p.plan(grid, Pose2D(-1.5, 2.5), Pose2D(1.5, 2.5))
    with pytest.raises(OutOfBounds, match="not a finite"):
        p.plan(grid, Pose2D(math.nan, 2.5), Pose2D(1.5, 2.5))
    with pytest.raises(OutOfBounds, match="empty"):
        p.plan(OccupancyGrid(0.05, Pose2D(), np.zeros((0, 0), dtype=np.int8)), Pose2D(), Pose2D(1, 1))


def test_obstacle_free_map_plans_straight():
    grid = OccupancyGrid(0.1, Pose2D(), np.zeros((50, 50), dtype=np.int8))
    for cls in (AStarPlanner, ForwardAStarPlanner):
        result = make(cls, smooth=True).plan(grid, Pose2D(0.25, 0.25), Pose2D(4.05, 2.45))
        assert result.found and result.inflections == 0 and math.isinf(result.min_clearance)


def test_rrt_is_seeded_and_bounded():
    grid = np.zeros((40, 40), dtype=bool)
    grid[5:35, 20] = True
    a = make(RRTPlanner, run_seed=3).plan_cells(grid, (20, 2), (20, 37))
    b = make(RRTPlanner, run_seed=3).plan_cells(grid, (20, 2), (20, 37))
    c = make(RRTPlanner, run_seed=4).plan_cells(grid, (20, 2), (20, 37))
    assert a.found and b.found and c.found
    np.testing.assert_array_equal(a.stats["waypoints"], b.stats["waypoints"])
    assert not np.array_equal(a.stats["waypoints"], c.stats["waypoints"])
    assert a.stats["collisions"] == 0
    explicit = make(RRTPlanner, run_seed=0, seed=11).plan_cells(grid, (20, 2), (20, 37))
    again = make(RRTPlanner, run_seed=99, seed=11).plan_cells(grid, (20, 2), (20, 37))
    np.testing.assert_array_equal(explicit.stats["waypoints"], again.stats["waypoints"])
    few = make(RRTPlanner, max_iterations=5).plan_cells(grid, (20, 2), (20, 37))
    assert not few.found and "5 iterations" in few.reason


def test_cell_path_problem_names_the_fault():
    grid = grid_from("""
    ...
    .#.
    ...
    """)
    ok = np.array([(0, 0), (0, 1), (0, 2), (1, 2), (2, 2)])
    assert cell_path_problem(grid, ok, (0, 0), (2, 2)) == ""
    assert "blocked" in cell_path_problem(grid, np.array([(0, 0), (1, 1), (2, 2)]), (0, 0), (2, 2))
    assert "8-neighbour" in cell_path_problem(grid, np.array([(0, 0), (0, 2), (2, 2)]), (0, 0), (2, 2))
    assert "corner" in cell_path_problem(grid, np.array([(0, 1), (1, 2)]), (0, 1), (1, 2))
    assert "not" in cell_path_problem(grid, ok, (0, 0), (2, 1))


def test_workspaces_of_several_sizes_do_not_interfere():
    small = np.zeros((8, 8), dtype=bool)
    big = np.zeros((64, 64), dtype=bool)
    p = make(AStarPlanner)
    for _ in range(3):
        assert math.isclose(p.plan_cells(small, (0, 0), (7, 7)).length, 7 * math.sqrt(2))
        assert math.isclose(p.plan_cells(big, (0, 0), (63, 0)).length, 63)
