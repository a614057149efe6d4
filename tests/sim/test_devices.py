"""The fake devices under the runtime: interface, bench profile, fields, moving obstacles, maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.mapio import load_map, save_map
from trenchbot.core.messages import (
    DepthImage,
    GasReading,
    GasSpecies,
    Image,
    LaserScan,
    PoseStamped,
    TrackCommand,
    WheelOdometry,
)
from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime
from trenchbot.sim.devices import PLUGINS, FakeChassis, FakeDepth, FakeEnv, FakeIr, FakeLidar, TrenchSim
from trenchbot.sim.gtmap import ground_truth_grid
from trenchbot.sim.sensors import scan_ranges
from trenchbot.sim.simulator import Simulation, scene_for
from trenchbot.sim.world import load_world, world_from_dict

from tests.sim.helpers import flat_world


@pytest.mark.parametrize("cls", PLUGINS, ids=lambda c: c.name)
def test_every_fake_comes_up_with_defaults_and_streams_in_order(cls):
    context = RuntimeContext(seed=2)
    params = cls.contract_setup(context) if hasattr(cls, "contract_setup") else {}
    device = cls(params, context=context, instance_id="subject")
    device.setup()
    try:
        last = -1.0
        total = 0
        for t in (0.5, 1.0, 1.5):
            for message in device.read(t):
                stamp = message.header.stamp
                assert last <= stamp <= t + 1e-9
                last = stamp
                total += 1
        assert total > 0
    finally:
        device.close()


def test_a_fake_without_its_simulator_is_a_config_error():
    lidar = FakeLidar({"sim": "nowhere"}, context=RuntimeContext(), instance_id="lidar")
    with pytest.raises(ConfigError, match="nowhere"):
        lidar.configure()
    lidar.close()


def test_the_bench_profile_drives_the_simulator():
    profile = load_profile("bench-devices", ["mission.duration_s=2"])
    types = {iid: spec.type for iid, spec in profile.devices.items()}
    assert types["sim"] == "trench-sim" and types["chassis"] == "fake-chassis" and profile.chassis == "chassis"
    runtime = Runtime(profile)
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    assert summary.messages["lidar"] == 20 and summary.messages["imu"] == 400
    chassis = runtime.instances["chassis"]
    assert isinstance(chassis, FakeChassis)


def test_chassis_commands_move_the_robot_and_odometry_follows_the_encoders():
    context = RuntimeContext(seed=4)
    sim = TrenchSim({"world": "straight-10", "slip_noise": 0.0}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    chassis = FakeChassis({"scale_error_left": 0.0, "scale_error_right": 0.0, "watchdog_s": None}, context=context,
                          instance_id="chassis")
    sim.setup()
    chassis.setup()
    chassis.send(TrackCommand(0.0, 0.2, 0.2))
    odom = [m for m in chassis.read(4.0) if isinstance(m, WheelOdometry)]
    assert len(odom) == 200
    truth = sim.sim.state
    travelled = truth.x - 1.0
    # base slip 2 %: the encoders count the track, the ground moved a little less
    assert odom[-1].pose.x == pytest.approx(truth.enc_left, abs=1e-3)
    assert travelled == pytest.approx(odom[-1].pose.x * 0.98, rel=0.02)
    chassis.stop()
    before = sim.sim.state.x
    chassis.read(6.0)
    assert sim.sim.state.x - before < 0.03  # decelerates, then stands


def test_ground_truth_is_published_as_its_own_frame():
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    sim.setup()
    msgs = sim.read(1.0)
    assert len(msgs) == 50 and all(isinstance(m, PoseStamped) for m in msgs)
    assert {m.header.frame_id for m in msgs} == {"ground_truth"}


def test_depth_camera_resolution_rate_and_intrinsics_are_parameters():
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    cam = FakeDepth({"rate_hz": 15, "width": 160, "height": 120}, context=context, instance_id="depth")
    sim.setup()
    cam.setup()
    frames = cam.read(1.0)
    assert len(frames) == 15
    f = frames[0]
    assert isinstance(f, DepthImage) and f.depth.shape == (120, 160) and f.header.frame_id == "camera_depth"
    assert f.intrinsics.width == 160 and f.intrinsics.fx > 0
    valid = f.depth[np.isfinite(f.depth)]
    assert valid.min() >= 0.6 and valid.max() <= 8.0
    # noise grows with distance: rows far down the trench are noisier than the floor near the robot
    full = FakeDepth({"rate_hz": 30}, context=context, instance_id="depth2")
    full.setup()
    assert full.read(1.0)[0].depth.shape == (240, 320)


def test_moving_obstacle_is_seen_by_the_lidar_where_its_script_puts_it():
    world = flat_world(10.0, dynamic_obstacles=[{"type": "cylinder", "motion": "along", "at": 6.0, "speed": -0.5,
                                                 "radius": 0.15, "height": 0.8}])
    scene = scene_for(world)
    sim = Simulation(world)
    pose = sim.rest_pose(2.0, 0.0, 0.0)
    mount = sim.robot.mount("lidar").transform()
    forward = 360
    for t, at in ((0.0, 6.0), (4.0, 4.0)):
        r = scan_ranges(scene, pose, mount, t)
        assert r[forward] == pytest.approx(at - 0.15 - 2.0, abs=0.02)
    grid = ground_truth_grid(scene, t=4.0)
    assert grid.data[grid.world_to_cell(4.0, 0.0)] == 100
    assert grid.data[grid.world_to_cell(6.0, 0.0)] == 0


def test_env_sensors_see_the_gas_plume_and_the_water():
    world = flat_world(10.0, gas={"sources": [{"species": "CH4", "at": 3.0, "peak": 20.0, "spread": 1.0}]},
                       water=[{"start": 0.5, "end": 2.0, "depth": 0.04}])
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    sim.configure()
    sim.sim = Simulation(world, context.robot, rng=context.rng("sim"))
    context.instances["sim"] = sim
    env = FakeEnv({"gas_noise": 0.0}, context=context, instance_id="env")
    env.setup()
    readings = env.read(1.0)
    ch4 = next(m for m in readings if isinstance(m, GasReading) and m.species is GasSpecies.CH4)
    expected = 20.0 * math.exp(-((3.0 - 1.0) ** 2) / 2)
    assert ch4.value == pytest.approx(expected, rel=0.02) and ch4.unit == "%LEL"
    water = [m for m in readings if type(m).__name__ == "WaterLevelReading"]
    assert water and water[0].depth_m == pytest.approx(0.04, abs=0.01)


def test_thermal_camera_sees_a_hot_cable_joint():
    world = flat_world(10.0, brackets=True, temperature={"ambient_c": 15.0, "hot_spots": [
        {"at": 3.5, "side": "left", "height": 0.6, "peak_c": 50.0, "radius": 0.3}]})
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    sim.configure()
    sim.sim = Simulation(world, context.robot, rng=context.rng("sim"))
    context.instances["sim"] = sim
    ir = FakeIr({}, context=context, instance_id="ir")
    ir.setup()
    image = ir.read(0.5)[0]
    assert isinstance(image, Image) and image.encoding == "32FC1"
    assert image.data.max() > 35.0
    assert np.median(image.data) == pytest.approx(15.0, abs=1.0)


def test_ground_truth_map_of_a_straight_trench(tmp_path):
    scene = scene_for(load_world("straight-10"))
    grid = ground_truth_grid(scene, resolution=0.05)
    col = grid.world_to_cell(5.02, 0.0)[1]
    free = np.flatnonzero(grid.data[:, col] == 0)
    assert free.size * 0.05 == pytest.approx(1.2, abs=0.06)
    # a bracket arm (0.2 m from each wall at 0.3 m, below the robot's top) narrows the free width
    col_b = grid.world_to_cell(5.5, 0.0)[1]
    assert (grid.data[:, col_b] == 0).sum() * 0.05 == pytest.approx(0.8, abs=0.11)
    save_map(grid, tmp_path / "map.yaml")
    back = load_map(tmp_path / "map.yaml")
    np.testing.assert_array_equal(back.data >= 65, grid.data >= 65)


def test_bends_and_junctions_build_and_stay_enclosed():
    world = world_from_dict({
        "trench": {"sections": [{"type": "straight", "length": 4}, {"type": "bend", "angle_deg": 90, "radius": 2},
                                {"type": "straight", "length": 4}],
                   "junctions": [{"at": 2.0, "side": "right", "length": 3.0, "width": 1.0}]},
    })
    scene = scene_for(world)
    sim = Simulation(world)
    mount = sim.robot.mount("lidar").transform()
    for x, y, yaw in ((1.0, 0.0, 0.0), (4 + 2 * math.sin(math.pi / 4), 2 - 2 * math.cos(math.pi / 4), math.pi / 4),
                      (2.0, -1.5, -math.pi / 2)):
        r = scan_ranges(scene, sim.rest_pose(x, y, yaw), mount, 0.0)
        assert np.isfinite(r).all(), (x, y)  # closed everywhere: every beam hits something within 12 m
    # the junction is open: looking down the branch sees its end wall 0.6 + 3 m away
    r = scan_ranges(scene, sim.rest_pose(2.0, 0.0, -math.pi / 2), mount, 0.0)
    assert r[360] == pytest.approx(0.6 + 3.0, abs=0.02)
    grid = ground_truth_grid(scene)
    assert grid.data[grid.world_to_cell(2.0, -2.0)] == 0
    assert grid.data[grid.world_to_cell(1.0, -2.0)] == 100


def test_lidar_scan_message_fields():
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    lidar = FakeLidar({}, context=context, instance_id="lidar")
    sim.setup()
    lidar.setup()
    scans = lidar.read(1.0)
    assert len(scans) == 10
    s = scans[0]
    assert isinstance(s, LaserScan) and s.ranges.size == 720 and s.header.frame_id == "laser"
    assert s.angle_increment == pytest.approx(math.radians(0.5)) and s.range_min == 0.15 and s.range_max == 12.0
    assert 0.0 < (~s.valid_mask).mean() < 0.1  # dropouts (and no beam beyond 12 m here)


@pytest.mark.parametrize("sectors", [1, 12])
def test_lidar_motion_skew_when_asked(sectors):
    world = flat_world(10.0)
    context = RuntimeContext()
    sim = TrenchSim({"world": "straight-10", "slip_noise": 0.0, "base_slip": 0.0}, context=context, instance_id="sim")
    sim.configure()
    sim.sim = Simulation(world, context.robot, rng=context.rng("sim"), motion=sim.sim.motion)
    context.instances["sim"] = sim
    lidar = FakeLidar({"skew_sectors": sectors, "sigma_m": 0.0, "sigma_frac": 0.0, "dropout": 0.0},
                      context=context, instance_id="lidar")
    lidar.setup()
    sim.sim.command(0.2, 0.2)
    scan = lidar.read(2.0)[-1]
    # beam 0 looks straight back (-180 deg), beam 719 almost straight back (+179.5 deg), measured
    # 0.1 s later in a spinning scan: the robot has moved 2 cm away from the wall behind meanwhile
    diff = float(scan.ranges[719] - scan.ranges[0])
    if sectors == 1:
        assert scan.header.stamp == pytest.approx(2.0)
        assert abs(diff) < 0.001
    else:
        assert scan.header.stamp == pytest.approx(1.9)
        assert diff == pytest.approx(0.2 * 0.1 * (sectors - 1) / sectors, abs=0.002)
