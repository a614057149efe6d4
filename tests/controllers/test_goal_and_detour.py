"""Robustness of both fusion policies (issue 8): an occupied goal, the guard vetoing DWA, depth returns
the LIDAR passes under, and a detour reference that must stay inside the walls."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.kinds import ControlInput
from trenchbot.core.mapio import save_map
from trenchbot.core.messages import Header, LaserScan, OccupancyGrid, Path, Pose2D, VelocityCommand
from trenchbot.plugins.controllers.dwa import DwaResult
from trenchbot.plugins.controllers.geometry import densify
from trenchbot.plugins.controllers.obstacle_layer import ObstacleLayer
from trenchbot.plugins.controllers.proposed import ProposedFusion
from trenchbot.plugins.controllers.traditional import TraditionalFusion
from trenchbot.plugins.planners.astar import AStarPlanner

from .scripted import nav_profile, run_mission

# ----------------------------------------------------------------------------- an occupied goal


def _prior_with_post(folder: Any) -> str:
    """The loopback corridor (walls at +-0.6 m) with a post at (4.0, 0.22), as a prior map file."""
    res = 0.05
    data = np.zeros((60, 240), dtype=np.int8)  # x from -1 to 11 m, y from -1.5 to 1.5 m
    ys = -1.5 + (np.arange(60) + 0.5) * res
    xs = -1.0 + (np.arange(240) + 0.5) * res
    data[np.abs(ys) >= 0.6, :] = 100
    data[np.ix_((ys > 0.19) & (ys < 0.25), (xs > 3.97) & (xs < 4.03))] = 100
    path = folder / "post.yaml"
    save_map(OccupancyGrid(res, Pose2D(-1.0, -1.5, 0.0), data), path)
    return str(path)


@pytest.mark.parametrize("fusion", ["proposed", "traditional"])
def test_a_goal_beside_a_small_obstacle_gives_way_to_the_nearest_free_cell(fusion: str, tmp_path: Any) -> None:
    # a post 0.19 m beside the goal: inside the planner's 0.2 m inscribed radius, so the planner refuses the goal
    profile = nav_profile(fusion, goal=4.0, box=(4.0, 0.22, 0.03, 0.03), duration=60.0)
    profile["fusion"]["params"]["map"] = _prior_with_post(tmp_path)
    _runtime, summary, truth = run_mission(profile)
    nav = summary["navigation"]
    assert nav["success"], nav
    assert nav["goal_substituted"] is True
    assert math.hypot(nav["plan_goal"][0] - 4.0, nav["plan_goal"][1]) <= 0.1
    assert nav["plan_failures"] <= 2  # retries of the goal itself during the last centimetres
    assert truth["min_clearance"] > 0.0


def test_a_goal_in_the_wall_is_not_reached_and_the_robot_waits_then_gives_up() -> None:
    profile = nav_profile("proposed", goal=4.0, box=(9.0, 0.0, 0.1, 0.1), duration=60.0)
    profile["fusion"]["params"].update(goal=[4.0, 0.62], max_plan_failures=3, plan_retry_s=0.5)
    _runtime, summary, truth = run_mission(profile)
    nav = summary["navigation"]
    assert nav["success"] is False
    assert "GoalOccupied" in nav["failure"]
    assert nav["plan_failures"] == 3  # three retries of the goal itself, from the nearest free cell
    assert nav["time_s"] < 40.0
    assert truth["min_clearance"] > 0.0


def test_a_box_that_leaves_the_goal_lets_the_robot_finish() -> None:
    # the box stands on the goal until t = 22 s, then goes away; the robot drives up to it (the goal is
    # occupied: ten failed plans in a row would have ended the mission at t = 10 s), waits, then finishes
    profile = nav_profile("proposed", goal=4.0, box=(4.0, 0.0, 0.12, 0.12), velocity=(200.0, 0.0),
                          moves=(22.0, 22.1), duration=80.0)
    _runtime, summary, truth = run_mission(profile)
    nav = summary["navigation"]
    assert nav["success"], nav
    assert nav["time_s"] > 22.0  # it waited for the box
    assert truth["min_clearance"] > 0.0


# ----------------------------------------------------------------------------- guard and DWA


class _StubLocal:
    """A local planner whose ranking is given: sample i costs costs[i]; compute returns the cheapest."""

    instance_id = "dwa"

    def __init__(self, samples: list[tuple[float, float]], costs: list[float]) -> None:
        self.samples = np.asarray(samples, dtype=float)
        self.costs = np.asarray(costs, dtype=float)
        self.last_result: DwaResult | None = None

    def compute(self, inputs: ControlInput) -> VelocityCommand:
        n = len(self.samples)
        self.last_result = DwaResult(self.samples, np.zeros((n, 1, 3)), np.zeros(n), np.isfinite(self.costs),
                                     self.costs, int(np.argmin(self.costs)), (1.0, 0.0), False)
        best = self.samples[int(np.argmin(self.costs))]
        return VelocityCommand(inputs.stamp, float(best[0]), float(best[1]))

    def reset(self) -> None:
        self.last_result = None


def _policy_with(local: _StubLocal) -> TraditionalFusion:
    fusion = TraditionalFusion({"goal": [5.0, 0.0]}, context=RuntimeContext())
    fusion.configure()
    fusion.local = local  # type: ignore[assignment]
    return fusion


def test_a_dwa_pick_the_guard_would_stop_gives_way_to_the_next_one_it_allows() -> None:
    # a wall 2 cm beside the body's left side: turning left swings the body into it, straight on does not
    side = np.array([[x, 0.17] for x in np.linspace(-0.3, 1.5, 37)])
    local = _StubLocal([(0.2, 0.5), (0.2, 0.0), (0.0, 0.0)], [1.0, 2.0, 3.0])
    fusion = _policy_with(local)
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [5.0, 0.0]]))
    inputs = ControlInput(0.0, Pose2D(), VelocityCommand(0.0, 0.2, 0.0), path, None, side)
    cmd = fusion.run_local_planner(inputs, path)
    assert (cmd.linear, cmd.angular) == (0.2, 0.0)
    assert fusion.guard_vetoes == 1
    fusion.close()


def test_when_the_guard_allows_no_dwa_sample_the_robot_stops() -> None:
    wall = np.array([[0.3, y] for y in np.linspace(-0.3, 0.3, 13)])  # 5 cm ahead of the front
    fusion = _policy_with(_StubLocal([(0.2, 0.0), (0.1, 0.0)], [1.0, 2.0]))
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [5.0, 0.0]]))
    cmd = fusion.run_local_planner(ControlInput(0.0, Pose2D(), VelocityCommand(0.0, 0.2, 0.0), path, None, wall), path)
    assert (cmd.linear, cmd.angular) == (0.0, 0.0)
    fusion.close()


# ----------------------------------------------------------------------------- held depth returns

N = 360
ANGLES = -math.pi + np.arange(N) * 2 * math.pi / N


def _scan(t: float, ranges: np.ndarray) -> LaserScan:
    return LaserScan(Header(t, "base_link"), -math.pi, ANGLES[-1], 2 * math.pi / N, 0.0, 0.1, 0.0, 12.0,
                     ranges.astype(np.float32))


def _arm_cells(layer: ObstacleLayer) -> int:
    pts = layer.occupied_points()
    return int(np.sum((np.abs(pts[:, 0] - 1.0) < 0.06) & (np.abs(pts[:, 1]) < 0.06)))


def test_a_depth_return_is_held_against_lidar_beams_that_pass_under_it() -> None:
    ahead = np.abs(ANGLES) < math.radians(1.5)
    far = np.full(N, 3.0)
    seen = far.copy()
    seen[ahead] = 1.0  # the camera sees an arm 1 m ahead; the LIDAR plane passes under it to 3 m
    layer = ObstacleLayer(persistence_s=3.0, hold_s=5.0)
    for k in range(2):
        layer.update(Pose2D(), _scan(0.1 * k, seen), held=ahead)
    assert _arm_cells(layer) > 0
    for k in range(10):  # the camera has lost it (too near); LIDAR beams cross its cell every scan
        layer.update(Pose2D(), _scan(0.2 + 0.1 * k, far), held=np.zeros(N, dtype=bool))
    assert _arm_cells(layer) > 0
    plain = ObstacleLayer(persistence_s=3.0)
    for k in range(2):
        plain.update(Pose2D(), _scan(0.1 * k, seen))
    for k in range(3):
        plain.update(Pose2D(), _scan(0.2 + 0.1 * k, far))
    assert _arm_cells(plain) == 0  # without provenance the LIDAR clears it at once
    # the camera seeing through the cell clears it; otherwise it expires after hold_s
    for k in range(3):
        layer.update(Pose2D(), _scan(1.3 + 0.1 * k, far), held=ahead, held_origin=(0.22, 0.0))
    assert _arm_cells(layer) == 0
    for k in range(2):
        layer.update(Pose2D(), _scan(2.0 + 0.1 * k, seen), held=ahead)
    layer.update(Pose2D(), _scan(7.5, far), held=np.zeros(N, dtype=bool))
    assert _arm_cells(layer) == 0
    with pytest.raises(Exception, match="held mask"):
        layer.update(Pose2D(), _scan(8.0, far), held=np.zeros(3, dtype=bool))


# ----------------------------------------------------------------------------- the detour reference


def _corridor_map(length: float = 20.0) -> OccupancyGrid:
    res = 0.05
    rows, cols = round(3.0 / res), round(length / res)
    data = np.full((rows, cols), -1, dtype=np.int8)  # outside the trench: never seen
    ys = -1.5 + (np.arange(rows) + 0.5) * res
    inside = np.abs(ys) < 0.6
    data[inside, :] = 0
    data[np.abs(np.abs(ys) - 0.625) < 0.03, :] = 100
    return OccupancyGrid(res, Pose2D(-2.0, -1.5, 0.0), data)


def _policy_on(prior: OccupancyGrid) -> tuple[ProposedFusion, Any]:
    ctx = RuntimeContext()
    fusion = ProposedFusion({"goal": [8.0, 0.0]}, context=ctx)
    fusion.configure()
    planner = AStarPlanner({"unknown": "free", "inscribed_radius": 0.2}, context=ctx)
    planner.configure()
    fusion.planner = planner  # type: ignore[assignment]
    fusion.prior = prior
    return fusion, planner


def _layer_sees(layer: ObstacleLayer, cells: np.ndarray, value: float, stamp: float) -> None:
    res = layer.resolution
    cols = np.floor(cells[:, 0] / res).astype(np.int64) - layer.origin[0]
    rows = np.floor(cells[:, 1] / res).astype(np.int64) - layer.origin[1]
    layer.logodds[rows, cols] = value
    if value > 0:
        layer.last_hit[rows, cols] = stamp


def test_a_detour_reference_never_leaves_the_trench_through_unseen_cells() -> None:
    fusion, planner = _policy_on(_corridor_map())
    layer = fusion.layer
    layer.recentre(2.0, 0.0)
    layer.stamp = 10.0
    xs = np.arange(0.0, 4.5, 0.05) + 0.025
    ys = np.arange(-0.575, 0.6, 0.05)
    free = np.array([[x, y] for x in xs for y in ys])
    _layer_sees(layer, free, -2.0, 10.0)  # the trench seen free up to 4.5 m, walls seen only up to 2 m
    walls = np.array([[x, s * 0.625] for x in xs[xs < 2.0] for s in (-1, 1)])
    _layer_sees(layer, walls, 2.0, 10.0)
    box = np.array([[3.025, y] for y in ys])  # a box across the trench, for a moment
    _layer_sees(layer, box, 2.0, 10.0)
    reference = fusion.local_reference(Pose2D(1.0, 0.0, 0.0), (4.0, 0.0))
    assert reference is None  # no way past the box inside the trench; none behind the walls either
    _layer_sees(layer, box[np.abs(box[:, 1]) < 0.3], -2.0, 10.0)  # the box has moved to the side
    _layer_sees(layer, box[box[:, 1] < -0.3], -2.0, 10.0)
    reference = fusion.local_reference(Pose2D(1.0, 0.0, 0.0), (4.0, 0.0))
    assert reference is not None
    assert np.all(np.abs(reference[:, 1]) < 0.6)
    assert np.sum(np.linalg.norm(np.diff(reference, axis=0), axis=1)) < 4.0
    planner.close()
    fusion.close()


def test_dwa_inside_its_margin_never_creeps_nearer_to_what_it_is_near() -> None:
    from trenchbot.plugins.controllers.dwa import DwaController
    from trenchbot.plugins.controllers.geometry import to_body
    from trenchbot.plugins.controllers.safety import rectangle_distance

    dwa = DwaController({}, context=RuntimeContext())
    dwa.setup()
    wall = np.array([[0.27, y] for y in np.linspace(-0.6, 0.6, 49)])  # 2 cm ahead of the nose: inside the margin
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [3.0, 0.0]]))
    pose, vel = Pose2D(), VelocityCommand(0.0, 0.0, 0.0)
    start = float(rectangle_distance(to_body(wall, pose), 0.25, 0.15).min())
    for k in range(30):
        try:
            vel = dwa.compute(ControlInput(0.1 * k, pose, vel, path, None, wall))
        except Exception:
            vel = VelocityCommand(0.1 * k, 0.0, 0.0)
        pose = Pose2D(pose.x + vel.linear * 0.1 * math.cos(pose.yaw), pose.y + vel.linear * 0.1 * math.sin(pose.yaw),
                      pose.yaw + vel.angular * 0.1)
        assert dwa.last_result is None or dwa.last_result.escape
        assert float(rectangle_distance(to_body(wall, pose), 0.25, 0.15).min()) >= start - 2e-3
    dwa.close()


def test_a_replan_sees_through_a_trail_the_map_kept_but_the_layer_saw_clear() -> None:
    grid = _corridor_map()
    data = grid.data.copy()
    ys = -1.5 + (np.arange(data.shape[0]) + 0.5) * 0.05
    col = round((3.0 + 2.0) / 0.05)
    data[np.abs(ys) < 0.6, col] = 100  # a box's trail across the trench, kept by the map
    ghost = OccupancyGrid(0.05, grid.origin, data)
    fusion, planner = _policy_on(ghost)
    layer = fusion.layer
    layer.recentre(2.0, 0.0)
    xs = np.arange(0.0, 5.0, 0.05) + 0.025
    free = np.array([[x, y] for x in xs for y in np.arange(-0.575, 0.6, 0.05)])
    _layer_sees(layer, free, -2.0, 10.0)  # the layer has seen the trench free since the box went
    arm = np.array([[3.025, 0.425], [3.025, 0.475]])
    layer.held_hit[np.floor(arm[:, 1] / 0.05).astype(int) - layer.origin[1],
                   np.floor(arm[:, 0] / 0.05).astype(int) - layer.origin[0]] = 9.0  # the camera saw something there
    cleared = fusion._clear_seen_free(ghost, Pose2D())

    def row(y: float) -> int:
        return int(np.floor((y + 1.5) / 0.05))

    assert cleared.data[row(0.0), col] == 0 and cleared.data[row(-0.3), col] == 0  # the trail is gone
    assert cleared.data[row(0.45), col] == 100  # not where the depth camera saw something
    assert cleared.data[row(0.625), col] == 100 and cleared.data[row(-0.625), 10] == 100  # the walls stay
    planner.close()
    fusion.close()


# ----------------------------------------------------------------------------- back onto the global path


def _policy_on_a_line(**params: Any) -> ProposedFusion:
    from trenchbot.plugins.controllers.geometry import PathCursor

    fusion = ProposedFusion({"goal": [8.0, 0.0], **params}, context=RuntimeContext())
    fusion.configure()
    points = densify(np.array([[0.0, 0.0], [8.0, 0.0]]), 0.05)
    fusion.global_path = Path(Header(0.0, "map"), points)
    fusion.global_cursor = PathCursor(points)
    return fusion


def _inputs(pose: Pose2D, obstacles: np.ndarray) -> ControlInput:
    return ControlInput(5.0, pose, VelocityCommand(5.0, 0.2, 0.0), None, None, obstacles)


def test_the_way_back_onto_the_path_is_a_straight_line_to_a_point_ahead_on_it() -> None:
    fusion = _policy_on_a_line()
    pose = Pose2D(3.0, 0.08, 0.0)  # a detour's end: 8 cm beside the path
    join = fusion._rejoin(_inputs(pose, np.zeros((0, 2))), 3.0)
    assert join is not None
    path, s_join = join
    assert s_join == pytest.approx(4.5)  # rejoin_distance 1.5 m ahead
    pts = path.points
    assert tuple(pts[0]) == pytest.approx((3.0, 0.08))
    on_line = pts[pts[:, 0] <= 4.5 + 1e-9]
    assert np.allclose(on_line[:, 1], 0.08 * (4.5 - on_line[:, 0]) / 1.5, atol=1e-9)  # straight to (4.5, 0)
    assert np.allclose(pts[pts[:, 0] > 4.5 + 1e-9, 1], 0.0)  # then the rest of the global path
    assert tuple(pts[-1]) == pytest.approx((8.0, 0.0))
    # the straight line is ~h^2/2L longer than the path beside it; steering back at 0.4 m, several times that
    length = float(np.sum(np.linalg.norm(np.diff(on_line, axis=0), axis=1)))
    assert length - 1.5 == pytest.approx(0.08**2 / 3.0, rel=0.05)
    fusion.close()


def test_the_way_back_keeps_the_guards_margin_or_is_not_taken() -> None:
    fusion = _policy_on_a_line()
    pose = Pose2D(3.0, 0.08, 0.0)
    # an obstacle just below the path 1.2 m ahead: a line to 4.5 m passes 0.15 m from it, inside width/2 + margin
    post = np.array([[4.2, -0.1]])
    join = fusion._rejoin(_inputs(pose, post), 3.0)
    assert join is not None
    _path, s_join = join
    assert s_join == pytest.approx(3.75)  # halved: the line to 3.75 m keeps 0.17 m from it
    # an obstacle right beside the robot: no straight way back; the tracker steers back at once
    assert fusion._rejoin(_inputs(pose, np.array([[3.3, -0.05]])), 3.0) is None
    assert _policy_on_a_line(rejoin_distance=0.0)._rejoin(_inputs(pose, np.zeros((0, 2))), 3.0) is None
    fusion.close()


def test_a_detour_ends_as_soon_as_the_path_ahead_is_free_again() -> None:
    from trenchbot.plugins.controllers.navigation import Blockage
    from trenchbot.plugins.controllers.pid_tracker import PidTracker

    for resume_when_clear in (True, False):
        fusion = _policy_on_a_line(resume_when_clear=resume_when_clear, local_reference=False)
        tracker = PidTracker({}, context=fusion.context)
        tracker.setup()
        fusion.tracker_ctl = tracker  # type: ignore[assignment]
        fusion.prior = _corridor_map()
        pose = Pose2D(3.0, 0.08, 0.0)
        fusion.pose = pose
        box = np.array([[4.0, 0.0]])  # where the box was when the detour began; the layer has not seen it since
        fusion.begin_episode(Blockage(box, 3.5, 4.6, (4.6, 0.0)))
        fusion.mode = "avoid"
        fusion.local_path = Path(Header(0.0, "map"), densify(np.array([[3.0, 0.08], [4.6, 0.0]]), 0.05))
        if resume_when_clear:
            command = fusion.navigate(_inputs(pose, np.zeros((0, 2))), 3.0)
            assert fusion.mode == "track" and fusion.detours_cut_short == 1
            assert fusion.track_path is not None and tuple(fusion.track_path.points[0]) == pytest.approx((3.0, 0.08))
            assert command.linear > 0
        else:
            fusion.local = _StubLocal([(0.2, 0.0)], [1.0])  # type: ignore[assignment]
            fusion.navigate(_inputs(pose, np.zeros((0, 2))), 3.0)
            assert fusion.mode == "avoid" and fusion.detours_cut_short == 0
        tracker.close()
        fusion.close()


def test_the_detour_circle_is_centred_on_the_obstacle_on_the_path_not_on_what_it_touches() -> None:
    fusion = _policy_on_a_line()
    fusion.pose = Pose2D(3.0, 0.0, 0.0)
    worker = np.array([[x, y] for x in (3.95, 4.0, 4.05) for y in (-0.2, -0.25, -0.3, -0.35, -0.4)])
    tray = np.array([[x, -0.425] for x in np.arange(4.0, 9.0, 0.05)])  # a cable tray the worker stands against
    points = np.vstack((worker, tray))
    fusion.confirmed_new_obstacles = lambda ignore_static=False: points  # type: ignore[method-assign]
    blockage = fusion.find_blockage(3.0)
    assert blockage is not None
    assert len(blockage.points) == len(points)  # the tray belongs to the worker's cluster
    # path points within one robot length (0.5 m) of the worker's points near the path (<= 0.25 m from it)
    assert blockage.s_from == pytest.approx(4.0 - 0.05 - math.sqrt(0.5**2 - 0.2**2), abs=0.06)
    assert blockage.s_to == pytest.approx(4.05 + math.sqrt(0.5**2 - 0.2**2), abs=0.06)  # not 9 m, past the tray
    assert blockage.local_goal[0] < 5.0
    fusion.close()


class _MapOnlySlam:
    """A SLAM stand-in that only has a map."""

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid

    def map(self) -> OccupancyGrid:
        return self.grid


def _slam_map(cells: list[tuple[float, float]]) -> OccupancyGrid:
    res = 0.05
    data = np.zeros((40, 200), dtype=np.int8)  # x from 0 to 10 m, y from -1 to 1 m
    for x, y in cells:
        data[int((y + 1.0) / res), int(x / res)] = 100
    return OccupancyGrid(res, Pose2D(0.0, -1.0, 0.0), data)


@pytest.mark.parametrize("side_structure", [True, False])
def test_what_the_slam_map_has_beside_the_path_since_it_was_planned_is_not_new(side_structure: bool) -> None:
    from trenchbot.plugins.controllers.obstacle_layer import StaticMask

    fusion = _policy_on_a_line(side_structure=side_structure)
    # planned on a map that had seen nothing down the trench
    fusion.static = StaticMask(_slam_map([]), margin=fusion.config.static_margin)
    fusion._static_frame = Pose2D()
    tray = [(x, 0.375) for x in np.arange(6.0, 8.0, 0.05)]  # mapped since, 0.375 m beside the path
    worker = [(5.0, 0.075), (5.05, 0.075)]  # mapped since too, but on the path
    low_tray = [(x, 0.175) for x in np.arange(2.0, 3.0, 0.05)]  # nearer the path than width/2 + 0.05
    # a worker standing at the corridor's edge (width/2 + 0.05 = 0.2 m), mapped since: the cells of
    # its far side lie beyond the edge, its near face within static_margin of them
    edge_worker = [(4.0, 0.225), (4.0, 0.275), (4.05, 0.225)]
    fusion.slam = _MapOnlySlam(_slam_map(tray + worker + low_tray + edge_worker))  # type: ignore[assignment]
    seen = np.array(
        [
            [6.5, 0.29], [7.0, 0.29],  # the depth camera's bracket ends, 8.5 cm in front of the mapped tray
            [5.0, 0.08], [5.05, 0.08],  # the worker
            [2.5, 0.15],  # in front of the low tray, on the path's corridor
            [4.0, 0.18],  # the edge worker's near face, inside the corridor
        ]
    )
    new = fusion.new_obstacles(seen)
    if side_structure:
        # the bracket ends are static; the workers and the corridor are not
        assert new.tolist() == seen[2:].tolist()
    else:
        assert new.tolist() == seen.tolist()
    fusion.close()
