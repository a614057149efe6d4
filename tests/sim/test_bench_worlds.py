"""The bench worlds' scripted workers: where they are when the bench missions meet them.

The closed-loop checks are the bench runs themselves (tests/inspection/test_bench.py drives the
inspection mission through inspection-30's worker; docs/navigation.md and docs/simulator.md give the
measured runs); these pin down the scripts, so that an edit that puts the worker somewhere the
missions cannot deal with shows here first.
"""

from __future__ import annotations

import pytest
from trenchbot.core.profile import load_profile
from trenchbot.sim.simulator import scene_for
from trenchbot.sim.world import builtin_worlds, load_world


def worker(name: str):
    scene = scene_for(load_world(name))
    assert len(scene.moving) == 1, f"{name}: one scripted worker"
    return scene, scene.moving[0]


def in_robot_path(obstacle, t: float, robot_width: float = 0.30) -> bool:
    """The obstacle overlaps the band a centred robot drives in (plus the follower's 2 cm)."""
    _, offset = obstacle.place(t)
    return abs(offset) < robot_width / 2 + 0.02 + obstacle.half_width


def test_the_bench_profiles_run_worlds_with_a_dynamic_obstacle() -> None:
    assert {"inspection-30", "straight-30-worker"} <= set(builtin_worlds())
    for profile, world in (("bench", "inspection-30"), ("bench-nav", "straight-30-worker")):
        assert load_profile(profile).devices["sim"].params["world"] == world
        assert load_world(world).dynamic_obstacles


def test_the_inspection_worker_stands_in_the_way_at_18_m_then_leaves_beyond_the_water() -> None:
    scene, obstacle = worker("inspection-30")
    water = scene.world.water[0]
    for t in (0.0, 30.0, 60.0, 141.0, 300.0):  # in the far end's corner, beyond the flooded section
        at, _ = obstacle.place(t)
        assert at > water.end + 4.0 and not in_robot_path(obstacle, t)
    for t in (91.5, 100.0, 108.0, 112.0):  # standing in the middle at 18 m while the robot arrives (~108 s)
        assert obstacle.place(t) == pytest.approx((18.0, 0.0))
        assert in_robot_path(obstacle, t)
    # walking in: never nearer the start than 18 m, so never back where the robot is on its schedule
    # (behind cp-16m at 16 m until 101.6 s)
    assert min(obstacle.place(t / 10)[0] for t in range(600, 1400)) == pytest.approx(18.0)
    at, _ = obstacle.place(125.0)
    assert 21.0 < at < 29.0  # walking back at 0.4 m/s, ahead of the robot (0.2 m/s)


def test_the_bench_nav_worker_stands_beside_the_path_with_room_for_the_robot() -> None:
    scene, obstacle = worker("straight-30-worker")
    half = scene.world.trench.width / 2
    for t in (10.0, 70.0, 150.0):
        at, offset = obstacle.place(t)
        assert at == pytest.approx(14.5) and offset == pytest.approx(0.33)
        inner = offset - obstacle.half_width
        assert inner - 0.15 < 0.05  # within 5 cm of a centred robot's side: closer than DWA keeps, so it swerves
        assert inner + half > 0.30 + 0.2  # the gap on the other side takes the robot with 10 cm a side
    assert obstacle.place(0.0)[0] == pytest.approx(17.5)
    assert obstacle.place(200.0)[0] < 1.0  # gone to the start end after the mission
