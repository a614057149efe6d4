"""IMU pre-integration: analytic motions, bias Jacobians, boundaries and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import Header, ImuSample
from trenchbot.plugins.perception import so3
from trenchbot.plugins.perception.preintegration import GRAVITY, ImuPreintegrator


def imu(t: float, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, GRAVITY)) -> ImuSample:
    return ImuSample(Header(t, "imu"), tuple(gyro), tuple(accel))


def stream(rate: float, duration: float, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, GRAVITY)) -> list[ImuSample]:
    n = round(duration * rate)
    return [imu(k / rate, gyro, accel) for k in range(n + 1)]


def test_so3_exp_log_roundtrip() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        phi = rng.normal(size=3)
        phi *= rng.uniform(0, math.pi - 1e-3) / np.linalg.norm(phi)
        assert np.allclose(so3.log(so3.exp(phi)), phi, atol=1e-9)
    assert np.allclose(so3.log(so3.exp([0.0, 0.0, math.pi - 1e-6])), [0.0, 0.0, math.pi - 1e-6], atol=1e-5)


def test_constant_yaw_rate_integrates_to_angle() -> None:
    pre = ImuPreintegrator.between(stream(200, 2.0, gyro=(0, 0, 0.3)), 0.0, 2.0)
    assert pre.delta_time == pytest.approx(2.0)
    assert pre.delta_yaw() == pytest.approx(0.6, abs=1e-9)
    assert pre.rotation_angle() == pytest.approx(0.6, abs=1e-9)


def test_resting_level_imu_predicts_no_motion() -> None:
    pre = ImuPreintegrator.between(stream(200, 1.0), 0.0, 1.0)
    r, v, p = pre.predict(np.eye(3), np.zeros(3), np.zeros(3))
    assert np.allclose(r, np.eye(3))
    assert np.allclose(v, 0.0, atol=1e-9)
    assert np.allclose(p, 0.0, atol=1e-9)


def test_constant_forward_acceleration_gives_half_a_t_squared() -> None:
    pre = ImuPreintegrator.between(stream(200, 2.0, accel=(0.5, 0, GRAVITY)), 0.0, 2.0)
    r, v, p = pre.predict(np.eye(3), np.array([0.2, 0, 0]), np.zeros(3))
    assert v == pytest.approx([0.2 + 0.5 * 2.0, 0, 0], abs=1e-9)
    assert p == pytest.approx([0.2 * 2.0 + 0.5 * 0.5 * 4.0, 0, 0], abs=1e-9)
    assert np.allclose(pre.residual(np.eye(3), [0.2, 0, 0], np.zeros(3), r, v, p), 0.0, atol=1e-9)


def test_circle_at_constant_speed_matches_closed_form() -> None:
    # Body moves on a circle: forward speed s, yaw rate w, centripetal specific force s*w to the left.
    s, w, duration = 0.2, 0.4, 3.0
    samples = stream(1000, duration, gyro=(0, 0, w), accel=(0, s * w, GRAVITY))
    pre = ImuPreintegrator.between(samples, 0.0, duration)
    _, v, p = pre.predict(np.eye(3), np.array([s, 0, 0]), np.zeros(3))
    yaw = w * duration
    expected = np.array([s / w * math.sin(yaw), s / w * (1 - math.cos(yaw)), 0.0])
    assert np.allclose(p, expected, atol=2e-3)
    assert np.allclose(v, [s * math.cos(yaw), s * math.sin(yaw), 0.0], atol=2e-3)


def test_interval_boundaries_are_exact_and_tile() -> None:
    samples = stream(100, 1.0, gyro=(0, 0, 1.0))
    whole = ImuPreintegrator.between(samples, 0.123, 0.877)
    assert whole.delta_time == pytest.approx(0.754)
    assert whole.delta_yaw() == pytest.approx(0.754, abs=1e-9)
    # Two consecutive intervals compose to the whole one.
    a = ImuPreintegrator.between(samples, 0.123, 0.5)
    b = ImuPreintegrator.between(samples, 0.5, 0.877)
    assert np.allclose(a.delta_rotation @ b.delta_rotation, whole.delta_rotation, atol=1e-12)


def test_reset_keeps_the_held_sample_for_streaming_use() -> None:
    pre = ImuPreintegrator(start_time=0.0)
    for sample in stream(100, 0.5, gyro=(0, 0, 0.2)):
        pre.add(sample)
    pre.reset(0.5)
    pre.integrate_to(0.75)
    assert pre.delta_yaw() == pytest.approx(0.05, abs=1e-12)


def test_gyro_bias_is_removed_and_first_order_correction_matches_reintegration() -> None:
    errors = []
    for scale in (1.0, 0.1):
        bias = np.array([0.01, -0.02, 0.03]) * scale
        samples = stream(200, 1.0, gyro=(0.1 + bias[0], -0.2 + bias[1], 0.3 + bias[2]), accel=(0.3, 0.1, GRAVITY))
        exact = ImuPreintegrator.between(samples, 0.0, 1.0, gyro_bias=bias)
        biased = ImuPreintegrator.between(samples, 0.0, 1.0)
        rot, vel, pos = biased.corrected(bias)
        rot_err = np.linalg.norm(so3.log(rot.T @ exact.delta_rotation))
        rot_raw = np.linalg.norm(so3.log(biased.delta_rotation.T @ exact.delta_rotation))
        vel_err = np.linalg.norm(vel - exact.delta_velocity)
        vel_raw = np.linalg.norm(biased.delta_velocity - exact.delta_velocity)
        pos_err = np.linalg.norm(pos - exact.delta_position)
        pos_raw = np.linalg.norm(biased.delta_position - exact.delta_position)
        assert rot_err < 0.02 * rot_raw and vel_err < 0.02 * vel_raw and pos_err < 0.02 * pos_raw
        errors.append(vel_err)
    # First order: the residual error is second order in the bias change (10x smaller bias -> ~100x).
    assert errors[0] / errors[1] > 50


def test_covariance_grows_and_is_symmetric_positive() -> None:
    short = ImuPreintegrator.between(stream(200, 0.5), 0.0, 0.5)
    long = ImuPreintegrator.between(stream(200, 2.0), 0.0, 2.0)
    assert np.allclose(long.covariance, long.covariance.T)
    assert np.all(np.linalg.eigvalsh(long.covariance) > -1e-15)
    assert np.trace(long.covariance) > np.trace(short.covariance) > 0
    # Rotation variance grows linearly with time: sigma^2 * T per axis.
    assert long.covariance[2, 2] == pytest.approx(long.gyro_noise_density**2 * 2.0, rel=1e-6)


def test_mount_rotation_is_applied() -> None:
    # IMU mounted upside down (roll 180 deg): its z rate is the body's -z rate.
    flip = so3.exp([math.pi, 0, 0])
    samples = stream(200, 1.0, gyro=(0, 0, 0.5), accel=(0, 0, -GRAVITY))
    pre = ImuPreintegrator.between(samples, 0.0, 1.0, base_from_imu=flip)
    assert pre.delta_yaw() == pytest.approx(-0.5, abs=1e-9)
    # Biases are in the IMU's axes (as AttitudeEstimate reports them): the IMU reads 0.5 + 0.1.
    biased = stream(200, 1.0, gyro=(0, 0, 0.6), accel=(0, 0, -GRAVITY))
    pre = ImuPreintegrator.between(biased, 0.0, 1.0, base_from_imu=flip, gyro_bias=(0, 0, 0.1))
    assert pre.delta_yaw() == pytest.approx(-0.5, abs=1e-9)
    raw = ImuPreintegrator.between(biased, 0.0, 1.0, base_from_imu=flip)
    rot, _, _ = raw.corrected((0, 0, 0.1))
    assert so3.yaw_of(rot) == pytest.approx(-0.5, abs=1e-9)


def test_bad_input_raises_typed_errors() -> None:
    pre = ImuPreintegrator(start_time=0.0)
    with pytest.raises(PerceptionError, match="no IMU sample"):
        pre.integrate_to(0.1)
    pre.add(imu(0.01))
    with pytest.raises(PerceptionError, match="older"):
        pre.add(imu(0.0))
    with pytest.raises(PerceptionError, match="non-finite"):
        pre.add(imu(0.02, gyro=(math.nan, 0, 0)))
    with pytest.raises(PerceptionError, match="gap"):
        pre.add(imu(5.0))
    with pytest.raises(PerceptionError, match="before t_start"):
        ImuPreintegrator.between([], 1.0, 0.5)
    with pytest.raises(PerceptionError, match="3x3"):
        ImuPreintegrator(base_from_imu=np.eye(2))
