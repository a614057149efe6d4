"""The fusion policies in closed loop: loopback corridor (1.2 m), ideal chassis, dead reckoning, A*,
and a scripted box obstacle; ground truth from the loopback chassis and the scripted box."""

from __future__ import annotations

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Pose2D, VelocityCommand
from trenchbot.plugins.controllers.proposed import ProposedFusion
from trenchbot.plugins.controllers.traditional import TraditionalFusion

from .scripted import nav_profile, run_mission


@pytest.mark.parametrize("fusion", ["proposed", "traditional"])
def test_free_corridor_reaches_the_goal_on_the_path(fusion: str) -> None:
    # the box sits out of the way, against the far wall beyond the goal
    _runtime, summary, truth = run_mission(nav_profile(fusion, goal=4.0, box=(9.0, 0.0, 0.1, 0.1)))
    nav = summary["navigation"]
    assert nav["success"], nav
    assert summary["success"] is True
    if fusion == "proposed":
        assert nav["time_s"] == pytest.approx(4.0 / 0.2, rel=0.15)  # constant cruise speed 0.2 m/s
    else:  # DWA from turning point to turning point of the (unsmoothed) A* path: slower, never faster
        assert 4.0 / 0.2 * 0.95 <= nav["time_s"] <= 4.0 / 0.2 * 1.5
        assert nav["local_planner_calls"] >= 2
    assert truth["travelled"] == pytest.approx(4.0, abs=0.3)
    assert nav["tracking_error_max_m"] < 0.05
    assert truth["min_clearance"] > 0.2
    assert nav["replans"] == 0


# out of the LIDAR's 12 m at planning time, then (at t = 1 s) at x = 4 m on the path's right
APPEARS = {"box": (30.0, -0.25, 0.15, 0.15), "velocity": (-260.0, 0.0), "moves": (1.0, 1.1)}


def test_the_global_path_avoids_an_obstacle_it_was_planned_with() -> None:
    _runtime, summary, truth = run_mission(nav_profile("proposed", goal=8.0, box=(4.0, -0.3, 0.15, 0.15)))
    nav = summary["navigation"]
    assert nav["success"], nav
    assert truth["min_clearance"] > 0.0
    assert nav["local_planner_calls"] == 0  # nothing new on the path: pure tracking


def test_proposed_detours_around_a_new_obstacle_once() -> None:
    _runtime, summary, truth = run_mission(nav_profile("proposed", goal=8.0, **APPEARS))
    nav = summary["navigation"]
    assert nav["success"], nav
    assert truth["min_clearance"] > 0.0  # never touched the box or a wall
    assert nav["local_planner_calls"] >= 1
    assert nav["obstacle_episodes"] >= 1
    assert nav["collision_stops"] == 0
    # tracking (outside the detour) stays on the path
    assert nav["tracking_error_m"] < 0.05


def test_traditional_runs_dwa_segment_by_segment() -> None:
    _runtime, summary, truth = run_mission(nav_profile("traditional", goal=8.0, **APPEARS))
    nav = summary["navigation"]
    assert nav["success"], nav
    assert truth["min_clearance"] > 0.0
    # DWA ran on every cycle of the mission, one call per segment between turning points
    assert nav["local_planner_cycles"] >= 0.9 * nav["time_s"] / 0.1
    assert nav["local_planner_calls"] >= 1


def test_an_obstacle_that_moves_onto_the_path_after_planning() -> None:
    # the box waits against the wall, then slides onto the path while the robot approaches
    _runtime, summary, truth = run_mission(
        nav_profile("proposed", goal=8.0, box=(4.5, 0.42, 0.12, 0.12), velocity=(0.0, -0.25), moves=(5.0, 7.0))
    )
    nav = summary["navigation"]
    assert nav["success"], nav
    assert truth["min_clearance"] > 0.0
    assert nav["obstacle_episodes"] >= 1


def test_a_blocked_corridor_stops_without_collision_and_gives_up() -> None:
    # a wall across the corridor: no way through; the robot must stop short and report failure. The
    # replan goes round through the unknown space beyond the corridor's walls (the planner takes
    # unknown as free) and the robot follows it until it is stuck again (about 100 s)
    _runtime, summary, truth = run_mission(
        nav_profile("proposed", goal=8.0, box=(4.0, 0.0, 0.1, 0.7), duration=150.0,
                    extra={"fusion": {"type": "proposed", "params": {"goal": [8.0, 0.0], "stuck_timeout_s": 5.0,
                                                                   "max_replans": 1}}})
    )
    nav = summary["navigation"]
    assert nav["success"] is False
    assert truth["min_clearance"] > 0.0
    assert nav["failure"]


def test_without_a_goal_the_policy_holds_still() -> None:
    fusion = ProposedFusion({}, context=RuntimeContext())
    fusion.setup()  # no peers needed without a mission
    cmd = fusion.step(ControlInput(0.1, Pose2D(), VelocityCommand(0, 0, 0), None))
    assert (cmd.linear, cmd.angular) == (0.0, 0.0)
    assert fusion.stats()["success"] is False
    fusion.close()


def test_a_mission_without_its_peers_is_a_config_error() -> None:
    fusion = TraditionalFusion({"goal": [5.0, 0.0]}, context=RuntimeContext())
    fusion.configure()
    with pytest.raises(ConfigError, match="no plugin instance 'tracker'"):
        fusion.activate()
    fusion.close()


def test_a_missing_prior_map_file_is_a_config_error(tmp_path) -> None:
    fusion = ProposedFusion({"goal": [5.0, 0.0], "map": str(tmp_path / "none.yaml")}, context=RuntimeContext())
    with pytest.raises(ConfigError, match="does not exist"):
        fusion.configure()
    fusion.close()
