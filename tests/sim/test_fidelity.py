"""The fidelity properties of the issue, as tests: analytic ranges, pitched scans hitting the floor,
hanging cables (absent from the scan, present in the depth image), the IMU at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.profile import RobotSpec
from trenchbot.sim.devices import FakeImu, TrenchSim
from trenchbot.sim.simulator import snapshot

from tests.sim.helpers import flat_world

HALF = 0.6


@pytest.fixture(scope="module")
def flat():
    return flat_world(10.0)


@pytest.mark.parametrize("y", [0.0, 0.2, -0.35])
def test_scan_in_a_straight_trench_matches_the_analytic_half_width(flat, y):
    snap = snapshot(flat, 5.0, y, 0.0)
    scan = snap.scan
    ly = snap.lidar_origin[1]
    angles = scan.angles
    sin = np.sin(angles)
    cos = np.cos(angles)
    with np.errstate(divide="ignore"):
        to_wall = np.where(sin > 0, (HALF - ly) / sin, (-HALF - ly) / sin)
        lx = snap.lidar_origin[0]
        to_end = np.where(cos > 0, (10.0 - lx) / cos, (0.0 - lx) / cos)
    expected = np.minimum(np.abs(to_wall), np.abs(to_end))
    ok = expected < 11.5
    assert ok.sum() > 600
    assert np.nanmax(np.abs(scan.ranges[ok] - expected[ok])) < 1e-4
    left = int(np.argmin(np.abs(angles - math.pi / 2)))
    right = int(np.argmin(np.abs(angles + math.pi / 2)))
    assert scan.ranges[left] == pytest.approx(HALF - ly, abs=1e-5)
    assert scan.ranges[right] == pytest.approx(HALF + ly, abs=1e-5)


@pytest.mark.parametrize("phi_deg", [3.0, 5.0, 10.0])
def test_a_scan_pitched_down_hits_the_floor_at_h_over_tan_phi(flat, phi_deg):
    snap = snapshot(flat, 2.0, 0.0, 0.0, pitch_deg=phi_deg, roll_deg=0.0, z=0.0)
    h = snap.lidar_origin[2]
    forward = int(np.argmin(np.abs(snap.scan.angles)))
    phi = math.radians(phi_deg)
    r = float(snap.scan.ranges[forward])
    # the beam meets the floor h / tan(phi) ahead of the LIDAR (range along the beam: h / sin(phi))
    assert r * math.cos(phi) == pytest.approx(h / math.tan(phi), rel=1e-5)
    hit = snap.lidar_origin + r * np.array([math.cos(phi), 0.0, -math.sin(phi)])
    assert hit[2] == pytest.approx(0.0, abs=1e-5)
    # beams to the side still hit the walls (pitch does not tilt them)
    left = int(np.argmin(np.abs(snap.scan.angles - math.pi / 2)))
    assert snap.scan.ranges[left] == pytest.approx(HALF, abs=1e-4)
    # pitched up, the same beam goes to the cover (1.5 m) or the far end wall, whichever is nearer
    up = snapshot(flat, 2.0, 0.0, 0.0, pitch_deg=-phi_deg, roll_deg=0.0, z=0.0)
    o = up.lidar_origin
    expected = min((10.0 - o[0]) / math.cos(phi), (1.5 - o[2]) / math.sin(phi))
    assert up.scan.ranges[forward] == pytest.approx(expected, rel=1e-5)


def test_a_level_robot_on_a_flat_floor_rests_level(flat):
    snap = snapshot(flat, 4.0, 0.0, 0.3)
    assert snap.pose.pitch == pytest.approx(0.0, abs=1e-9)
    assert snap.pose.roll == pytest.approx(0.0, abs=1e-9)
    assert snap.lidar_origin[2] == pytest.approx(RobotSpec().mount("lidar").z, abs=1e-9)


def test_hanging_cable_between_lidar_plane_and_robot_top_is_only_in_the_depth_image():
    robot = RobotSpec()
    lidar_h = robot.mount("lidar").z
    height = 0.25
    assert lidar_h < height < robot.top_height
    cable = {"at": 4.0, "height": height, "sag": 0.0, "diameter": 0.03, "direction": "across"}
    with_cable = flat_world(10.0, hanging_cables=[cable])
    without = flat_world(10.0)
    a = snapshot(with_cable, 2.0, 0.0, 0.0)
    b = snapshot(without, 2.0, 0.0, 0.0)
    # LIDAR: identical scans, the forward beams go on to the end wall
    np.testing.assert_array_equal(a.scan.ranges, b.scan.ranges)
    forward = int(np.argmin(np.abs(a.scan.angles)))
    assert a.scan.ranges[forward] == pytest.approx(10.0 - a.lidar_origin[0], abs=1e-4)
    # depth: the cable hides what lies behind it, in a band of rows at its distance and height
    cam_x = a.camera_origin[0]
    da, db = a.depth.depth, b.depth.depth
    changed = np.isfinite(da) & (~np.isfinite(db) | (db - da > 0.3))
    assert changed.sum() > 0.4 * da.shape[1]
    assert (changed.sum(axis=1) > 0.4 * da.shape[1]).any()  # the trench fills ~58 % of the view there
    np.testing.assert_allclose(da[changed], 4.0 - cam_x, atol=0.03)
    k = a.depth.intrinsics
    rows = np.nonzero(changed)[0]
    z_seen = a.camera_origin[2] - (rows - k.cy) / k.fy * da[changed]
    np.testing.assert_allclose(z_seen, height, atol=0.03)


def test_imu_at_rest_reads_gravity_and_zero_rate_within_noise():
    world = flat_world(10.0)
    context = RuntimeContext(seed=5)
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    sim.configure()
    from trenchbot.sim.simulator import Simulation

    sim.sim = Simulation(world, context.robot, rng=context.rng("sim"))  # the flat world, at rest
    context.instances["sim"] = sim
    imu = FakeImu({"gyro_bias": 0.0, "accel_bias": 0.0, "gyro_bias_walk": 0.0, "accel_bias_walk": 0.0},
                  context=context, instance_id="imu")
    imu.setup()
    samples = imu.read(5.0)
    assert len(samples) == 1000
    acc = np.array([s.linear_acceleration for s in samples])
    gyro = np.array([s.angular_velocity for s in samples])
    n = len(samples)
    cfg = imu.config
    np.testing.assert_allclose(acc.mean(axis=0), [0.0, 0.0, 9.80665], atol=4 * cfg.accel_noise / math.sqrt(n))
    np.testing.assert_allclose(gyro.mean(axis=0), [0.0, 0.0, 0.0], atol=4 * cfg.gyro_noise / math.sqrt(n))
    np.testing.assert_allclose(acc.std(axis=0), cfg.accel_noise, rtol=0.15)
    np.testing.assert_allclose(gyro.std(axis=0), cfg.gyro_noise, rtol=0.15)
    stamps = np.array([s.header.stamp for s in samples])
    np.testing.assert_allclose(np.diff(stamps), 1 / 200, atol=1e-9)


def test_imu_with_default_bias_still_reads_gravity_within_bias_and_noise():
    context = RuntimeContext(seed=1)
    sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    imu = FakeImu({}, context=context, instance_id="imu")
    sim.setup()
    imu.setup()
    acc = np.array([s.linear_acceleration for s in imu.read(2.0)])
    norm = np.linalg.norm(acc.mean(axis=0))
    assert norm == pytest.approx(9.80665, abs=5 * imu.config.accel_bias + 0.01)
