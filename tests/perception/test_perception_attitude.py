"""Attitude filters on synthetic MPU6050 streams: static tilt, motion, bias at rest, yaw rate, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import AttitudeEstimate, Header, ImuSample, Pose2D, WheelOdometry
from trenchbot.core.profile import Mount, RobotSpec
from trenchbot.plugins.perception.attitude_common import (
    accel_roll_pitch,
    euler_rate_matrix,
    expected_specific_force,
)
from trenchbot.plugins.perception.attitude_complementary import AttitudeComplementary
from trenchbot.plugins.perception.attitude_ekf import AttitudeEkf

FILTERS = [AttitudeComplementary, AttitudeEkf]
RATE = 200.0
BIAS = np.array([0.012, -0.02, 0.025])  # rad/s, a typical MPU6050 zero-rate offset (~1 deg/s)


def synth(
    angles_fn,
    duration: float,
    *,
    bias=BIAS,
    gyro_noise=0.001,
    accel_noise=0.02,
    seed=0,
    start=0.0,
) -> list[ImuSample]:
    """IMU samples for an attitude trajectory (roll, pitch, yaw)(t), no linear acceleration."""
    rng = np.random.default_rng(seed)
    out = []
    n = round(duration * RATE)
    h = 1e-4
    for k in range(n):
        t = start + k / RATE
        r, p, y = angles_fn(t)
        r2, p2, y2 = angles_fn(t + h)
        rates = np.array([r2 - r, p2 - p, y2 - y]) / h
        omega = np.linalg.solve(euler_rate_matrix(r, p), rates)
        gyro = omega + bias + rng.normal(0, gyro_noise, 3)
        accel = expected_specific_force(r, p) + rng.normal(0, accel_noise, 3)
        out.append(ImuSample(Header(t, "imu"), tuple(gyro), tuple(accel)))
    return out


def run(cls, samples, params=None, robot=None, odometry=None):
    f = cls(params or {}, context=RuntimeContext(robot=robot))
    f.setup()
    out: list[AttitudeEstimate] = []
    odometry = list(odometry or [])
    for s in samples:
        while odometry and odometry[0].header.stamp <= s.header.stamp:
            f.process(odometry.pop(0))
        out.extend(f.process(s))
    return f, out


def test_tilt_from_gravity() -> None:
    for roll, pitch in [(0.0, 0.0), (0.1, -0.2), (-0.5, 0.3)]:
        assert accel_roll_pitch(expected_specific_force(roll, pitch)) == pytest.approx((roll, pitch), abs=1e-12)
    # Nose down (positive pitch): the accelerometer's x reads -g sin(pitch).
    assert expected_specific_force(0.0, 0.1)[0] < 0


@pytest.mark.parametrize("cls", FILTERS)
def test_static_tilt_and_bias_learnt_at_rest(cls) -> None:
    roll, pitch = math.radians(4.0), math.radians(-3.0)
    samples = synth(lambda t: (roll, pitch, 0.0), 8.0)
    f, out = run(cls, samples)
    assert len(out) == len(samples)
    last = out[-1]
    assert last.attitude.roll == pytest.approx(roll, abs=math.radians(0.3))
    assert last.attitude.pitch == pytest.approx(pitch, abs=math.radians(0.3))
    assert np.allclose(last.gyro_bias, BIAS, atol=2e-3)
    assert abs(last.yaw_rate) < 3e-3
    assert f.stats()["rest_updates"] > 0.5 * len(samples)
    # Yaw stops drifting once the bias is known: last 3 s change less than 0.3 deg.
    yaw_3s_ago = out[-round(3 * RATE)].attitude.yaw
    assert abs(last.attitude.yaw - yaw_3s_ago) < math.radians(0.3)


@pytest.mark.parametrize("cls", FILTERS)
def test_tracks_pitching_motion(cls) -> None:
    # 3 s still, then a 0.5 Hz pitch oscillation of 8 deg (rough ground) and a slow roll ramp.
    def angles(t: float):
        if t < 3.0:
            return 0.0, 0.0, 0.0
        u = t - 3.0
        return math.radians(2.0) * min(u, 2.0) / 2.0, math.radians(8.0) * math.sin(math.pi * u), 0.0

    samples = synth(angles, 7.0)
    _, out = run(cls, samples)
    errors = [
        max(abs(e.attitude.roll - angles(e.header.stamp)[0]), abs(e.attitude.pitch - angles(e.header.stamp)[1]))
        for e in out
        if e.header.stamp > 3.0
    ]
    assert max(errors) < math.radians(1.0)


@pytest.mark.parametrize("cls", FILTERS)
def test_yaw_rate_while_turning_with_odometry_blocking_false_rest(cls) -> None:
    # 2 s still (bias learnt), then a slow turn at 0.02 rad/s: to the gyro alone this looks like
    # a still robot with a different bias; the wheel odometry says it is moving.
    def angles(t: float):
        return 0.0, 0.0, 0.0 if t < 2.0 else 0.02 * (t - 2.0)

    samples = synth(angles, 8.0)
    odometry = [
        WheelOdometry(Header(k / 50, "odom"), Pose2D(), 0.0, 0.0 if k / 50 < 2.0 else 0.02) for k in range(400)
    ]
    _, out = run(cls, samples, odometry=odometry)
    last = out[-1]
    assert last.yaw_rate == pytest.approx(0.02, abs=2e-3)
    at_start = next(e for e in out if e.header.stamp >= 2.0)
    turned = last.attitude.yaw - at_start.attitude.yaw
    assert turned == pytest.approx(0.02 * (last.header.stamp - at_start.header.stamp), abs=0.01)
    # Without odometry the gyro-only detector takes the slow turn for rest and learns a wrong bias.
    _, blind = run(cls, samples)
    assert abs(blind[-1].yaw_rate) < abs(last.yaw_rate) / 2


@pytest.mark.parametrize("cls", FILTERS)
def test_accelerometer_gated_during_bumps(cls) -> None:
    samples = synth(lambda t: (0.0, 0.0, 0.0), 3.0)
    bumped = []
    for s in samples:
        t = s.header.stamp
        if 2.0 < t < 2.2:
            a = np.asarray(s.linear_acceleration) + np.array([6.0, 0.0, 3.0])  # jolt, not gravity
            s = ImuSample(s.header, s.angular_velocity, tuple(a))
        bumped.append(s)
    f, out = run(cls, bumped)
    assert f.stats()["gated"] > 0
    assert max(abs(e.attitude.pitch) for e in out if e.header.stamp > 2.0) < math.radians(0.5)


@pytest.mark.parametrize("cls", FILTERS)
def test_mount_rotation_output_every_and_bias_reported_in_imu_axes(cls) -> None:
    # IMU mounted yawed by 90 deg: its x axis is the robot's y (left).
    robot = RobotSpec(sensors={**RobotSpec().sensors, "imu": Mount(z=0.06, yaw_deg=90.0)})
    pitch = math.radians(5.0)
    base_force = expected_specific_force(0.0, pitch)
    imu_force = (base_force[1], -base_force[0], base_force[2])
    samples = [ImuSample(Header(k / RATE, "imu"), (0.01, 0.0, 0.0), imu_force) for k in range(600)]
    _f, out = run(cls, samples, {"output_every": 10}, robot=robot)
    assert len(out) == 60
    assert out[-1].attitude.pitch == pytest.approx(pitch, abs=math.radians(0.2))
    assert out[-1].attitude.roll == pytest.approx(0.0, abs=math.radians(0.2))
    assert out[-1].gyro_bias == pytest.approx((0.01, 0.0, 0.0), abs=1e-3)


@pytest.mark.parametrize("cls", FILTERS)
def test_bad_samples_raise_typed_errors(cls) -> None:
    f = cls({}, context=RuntimeContext())
    f.setup()
    f.process(ImuSample(Header(1.0, "imu"), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    with pytest.raises(PerceptionError, match="non-finite"):
        f.process(ImuSample(Header(1.1, "imu"), (math.nan, 0.0, 0.0), (0.0, 0.0, 9.81)))
    with pytest.raises(PerceptionError, match="older"):
        f.process(ImuSample(Header(0.5, "imu"), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    # A long gap restarts the integration instead of integrating across it.
    f.process(ImuSample(Header(5.0, "imu"), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    assert f.stats()["restarts"] == 1
