"""Robot motion: tracked drive, slip on sand, terrain attitude, refusals, collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.sim.simulator import Simulation

from tests.sim.helpers import flat_world


def drive(sim: Simulation, left: float, right: float, seconds: float) -> None:
    sim.command(left, right)
    sim.advance_to(sim.time + seconds)


def test_straight_drive_on_a_flat_floor_without_slip_follows_the_tracks():
    sim = Simulation(flat_world(10.0), seed=1)
    sim.motion.base_slip = 0.0
    sim.motion.slip_noise = 0.0
    drive(sim, 0.2, 0.2, 5.0)
    s = sim.state
    # 0.2 m/s after the acceleration ramp (1 m/s^2 per track: 0.2 s to reach speed)
    assert s.x == pytest.approx(1.0 + 0.2 * 5.0 - 0.2 * 0.2 / 2, abs=0.003)
    assert s.y == pytest.approx(0.0, abs=1e-9)
    assert s.enc_left == pytest.approx(s.x - 1.0, abs=0.003)
    assert sim.stats.collisions == 0


def test_turning_on_the_spot_loses_yaw_rate_to_skid():
    sim = Simulation(flat_world(10.0), seed=1, start=(5.0, 0.0, 0.0))
    sim.motion.base_slip = 0.0
    sim.motion.slip_noise = 0.0
    drive(sim, -0.05, 0.05, 4.0)
    kinematic = 0.1 / sim.robot.track_width * 4.0
    assert 0.8 * kinematic < sim.state.yaw < 0.95 * kinematic
    assert math.hypot(sim.state.x - 5.0, sim.state.y) < 1e-6


def test_sand_slips_the_tracks_and_the_encoders_overcount():
    sandy = flat_world(10.0, floor={"sand": [{"start": 0.0, "end": 10.0, "slip": 0.2, "roughness": 0.0}]})
    sim = Simulation(sandy, seed=2)
    drive(sim, 0.2, 0.2, 10.0)
    travelled = sim.state.x - 1.0
    counted = sim.state.enc_left
    assert travelled < 0.85 * counted
    assert travelled > 0.6 * counted


def test_slope_pitches_the_robot_nose_up():
    world = flat_world(10.0, floor={"slopes": [{"at": 2.0, "length": 4.0, "angle_deg": 15.0}]})
    sim = Simulation(world, seed=0)
    drive(sim, 0.2, 0.2, 12.0)
    assert 3.0 < sim.state.x < 5.5
    assert math.degrees(sim.state.pitch) == pytest.approx(-15.0, abs=0.5)  # REP-103: nose up is negative
    assert sim.state.z == pytest.approx((sim.state.x - 2.0) * math.tan(math.radians(15)), abs=0.02)
    # and the IMU sees gravity tilted: +x specific force = g sin(15 deg)
    assert sim.state.accel[0] == pytest.approx(9.80665 * math.sin(math.radians(15)), abs=0.3)


def test_roll_from_a_bump_under_one_track():
    world = flat_world(10.0, floor={"bumps": [{"at": 5.0, "offset": 0.125, "radius": 0.3, "height": 0.05}]})
    sim = Simulation(world, seed=0, start=(5.0, 0.0, 0.0))
    assert sim.state.roll > math.radians(3)  # left side up: positive roll


@pytest.mark.parametrize(("height", "climbs"), [(0.05, True), (0.085, True), (0.12, False)])
def test_steps_higher_than_90_mm_are_refused(height, climbs):
    world = flat_world(10.0, floor={"steps": [{"at": 3.0, "height": height}]})
    sim = Simulation(world, seed=0)
    drive(sim, 0.2, 0.2, 15.0)
    if climbs:
        assert sim.state.x > 3.5
        assert sim.stats.refused_steps == 0
    else:
        assert sim.state.x < 3.0 - 0.25 + 0.05
        assert sim.stats.refused_steps == 1
        assert sim.state.contact


@pytest.mark.parametrize(("angle", "climbs"), [(30.0, True), (40.0, False)])
def test_slopes_steeper_than_35_deg_are_refused(angle, climbs):
    world = flat_world(10.0, floor={"slopes": [{"at": 3.0, "length": 1.5, "angle_deg": angle}]})
    sim = Simulation(world, seed=0)
    sim.motion.slip_noise = 0.0
    drive(sim, 0.2, 0.2, 20.0)
    if climbs:
        assert sim.state.x > 4.0
        assert sim.state.z > 0.5
        assert sim.stats.refused_slopes == 0
    else:
        assert sim.state.x < 3.6
        assert sim.stats.refused_slopes + sim.stats.refused_steps >= 1


def test_collision_with_an_obstacle_is_counted_once_and_the_robot_stops():
    world = flat_world(10.0, obstacles=[{"type": "box", "at": 4.0, "offset": 0.0, "size": [0.3, 0.4, 0.3]}])
    sim = Simulation(world, seed=0)
    drive(sim, 0.2, 0.2, 20.0)
    assert sim.stats.collisions == 1
    assert sim.stats.obstacle_collisions == 1
    front = sim.state.x + 0.25
    assert 3.8 < front <= 3.85 + 0.01
    assert sim.state.v == 0.0
    assert sim.stats.blocked_s > 5.0
    # backing off clears the contact; driving in again is a second collision
    drive(sim, -0.2, -0.2, 2.0)
    assert not sim.state.contact
    drive(sim, 0.2, 0.2, 5.0)
    assert sim.stats.collisions == 2


def test_low_debris_is_climbed_not_collided_with():
    world = flat_world(10.0, obstacles=[{"type": "box", "at": 4.0, "offset": 0.0, "size": [0.3, 0.6, 0.05]}])
    sim = Simulation(world, seed=0)
    drive(sim, 0.2, 0.2, 20.0)
    assert sim.stats.collisions == 0
    assert sim.state.x > 4.5


def test_driving_into_the_wall_is_a_collision():
    sim = Simulation(flat_world(10.0), seed=0, start=(5.0, 0.0, 90.0))
    drive(sim, 0.2, 0.2, 10.0)
    assert sim.stats.wall_collisions == 1
    assert sim.state.y < 0.6 - 0.25 + 0.01


def test_a_start_pose_inside_an_obstacle_is_a_config_error():
    from trenchbot.core.errors import ConfigError

    world = flat_world(10.0, obstacles=[{"type": "box", "at": 1.0, "offset": 0.0, "size": [0.3, 0.4, 0.3]}])
    with pytest.raises(ConfigError, match="start"):
        Simulation(world)


def test_same_seed_same_trajectory():
    world = flat_world(10.0, floor={"sand": [{"start": 0.0, "end": 10.0, "slip": 0.2}]})
    runs = []
    for _ in range(2):
        sim = Simulation(world, seed=9)
        drive(sim, 0.2, 0.25, 6.0)
        runs.append((sim.state.x, sim.state.y, sim.state.yaw))
    assert runs[0] == runs[1]
    other = Simulation(world, seed=10)
    drive(other, 0.2, 0.25, 6.0)
    assert (other.state.x, other.state.y) != runs[0][:2]
    assert np.isfinite(runs[0]).all()


def test_a_moving_obstacle_that_reaches_the_robot_is_a_collision():
    world = flat_world(10.0, dynamic_obstacles=[{"type": "box", "motion": "along", "at": 5.0, "speed": -0.4,
                                                 "size": [0.3, 0.4, 0.6]}])
    sim = Simulation(world, seed=0)
    drive(sim, 0.1, 0.1, 15.0)
    assert sim.stats.obstacle_collisions >= 1
    first = sim.stats.collision_log[0]
    # they meet where the box (from 5 m at -0.4 m/s) reaches the robot's front (from 1.25 m at 0.1 m/s)
    assert first["x"] + 0.25 == pytest.approx(5.0 - 0.15 - 0.4 * first["t"], abs=0.05)
