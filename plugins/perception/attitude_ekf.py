"""Roll / pitch / yaw and gyro bias from the MPU6050 with an extended Kalman filter (filterpy).

State ``x = [roll, pitch, yaw, b_x, b_y, b_z]`` (rad, rad/s; bias in base_link axes).

- Predict with the gyro: ``angles += dt * E(roll, pitch) @ (omega - b)``, bias a random walk.
  ``F`` is the analytic Jacobian; ``Q`` maps the gyro's white noise through ``E``.
- Update with the accelerometer: ``h(x) = g * (-sin p, cos p sin r, cos p cos r)``; its noise grows
  with ``| |a| - g |`` (dynamic acceleration is not gravity) and the update is skipped beyond
  ``accel_gate``.
- Zero-rate update while still (``RestDetector``): the gyro should read the bias alone,
  ``z = omega``, ``h(x) = b``. This is how the bias is estimated at rest; yaw drift stops with it.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from pydantic import Field
from trenchbot.plugins.perception.attitude_common import (
    GRAVITY,
    AttitudeConfig,
    AttitudeFilterBase,
    Vec3,
    accel_roll_pitch,
    euler_rate_matrix,
    expected_specific_force,
    wrap,
)


class _PresetPredictionEKF(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF with the nonlinear state prediction supplied by the caller."""

    next_x: np.ndarray

    def predict_x(self, u: Any = 0) -> None:
        self.x = self.next_x


def _accel_jacobian(x: np.ndarray) -> np.ndarray:
    roll, pitch = float(x[0, 0]), float(x[1, 0])
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    h = np.zeros((3, 6))
    h[:, 0] = GRAVITY * np.array([0.0, cp * cr, -cp * sr])
    h[:, 1] = GRAVITY * np.array([-cp, -sp * sr, -sp * cr])
    return h


def _accel_model(x: np.ndarray) -> np.ndarray:
    return expected_specific_force(float(x[0, 0]), float(x[1, 0])).reshape(3, 1)


_BIAS_H = np.hstack([np.zeros((3, 3)), np.eye(3)])


def _bias_jacobian(x: np.ndarray) -> np.ndarray:
    return _BIAS_H


def _bias_model(x: np.ndarray) -> np.ndarray:
    return x[3:6].copy()


class AttitudeEkf(AttitudeFilterBase):
    """IMU attitude (roll, pitch, yaw-rate) and gyro bias by an extended Kalman filter (filterpy)."""

    name: ClassVar[str] = "attitude-ekf"

    class Config(AttitudeConfig):
        gyro_noise: float = Field(2e-3, gt=0, description="gyro white noise, rad/s/sqrt(Hz)")
        bias_walk: float = Field(1e-4, gt=0, description="gyro bias random walk, rad/s^2/sqrt(Hz)")
        accel_noise: float = Field(0.05, gt=0, description="accelerometer noise per sample, m/s^2")
        accel_dynamic_gain: float = Field(
            4.0, ge=0, description="extra accelerometer std per m/s^2 of | |a| - g |"
        )
        rest_noise: float = Field(2e-3, gt=0, description="std of the zero-rate measurement at rest, rad/s")
        initial_tilt_std: float = Field(0.2, gt=0, description="rad")
        initial_bias_std: float = Field(0.05, gt=0, description="rad/s")

    config: Config

    def reset_state(self) -> None:
        c = self.config
        ekf = _PresetPredictionEKF(dim_x=6, dim_z=3)
        ekf.x = np.zeros((6, 1))
        ekf.x[3:6, 0] = self.base_from_imu @ np.asarray(c.initial_gyro_bias, dtype=np.float64)
        ekf.P = np.diag([c.initial_tilt_std**2] * 2 + [1e-6] + [c.initial_bias_std**2] * 3)
        self.ekf = ekf

    def step(self, stamp: float, dt: float, gyro: Vec3, accel: Vec3, first: bool, still_gyro: Vec3 | None) -> None:
        c = self.config
        ekf = self.ekf
        accel_err = abs(float(np.linalg.norm(accel)) - GRAVITY)
        if first:
            if accel_err <= c.accel_gate:
                ekf.x[0, 0], ekf.x[1, 0] = accel_roll_pitch(accel)
            return
        roll, pitch = float(ekf.x[0, 0]), float(ekf.x[1, 0])
        bias = ekf.x[3:6, 0]
        e = euler_rate_matrix(roll, pitch)
        w = gyro - bias
        _, q, r = w
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        tp = sp / cp
        a = q * sr + r * cr
        f = np.eye(6)
        f[0, 0] += dt * (q * cr - r * sr) * tp
        f[0, 1] += dt * a / cp**2
        f[1, 0] += dt * (-q * sr - r * cr)
        f[2, 0] += dt * (q * cr - r * sr) / cp
        f[2, 1] += dt * a * sp / cp**2
        f[0:3, 3:6] = -dt * e
        q_mat = np.zeros((6, 6))
        q_mat[0:3, 0:3] = (c.gyro_noise**2 * dt) * (e @ e.T)
        q_mat[3:6, 3:6] = np.eye(3) * (c.bias_walk**2 * dt)
        next_x = ekf.x.copy()
        next_x[0:3, 0] += dt * (e @ w)
        ekf.next_x = next_x
        ekf.F = f
        ekf.Q = q_mat
        ekf.predict()
        if accel_err <= c.accel_gate:
            std = c.accel_noise + c.accel_dynamic_gain * accel_err
            ekf.update(accel.reshape(3, 1), _accel_jacobian, _accel_model, R=np.eye(3) * std**2)
        else:
            self.gated += 1
        if still_gyro is not None:
            ekf.update(gyro.reshape(3, 1), _bias_jacobian, _bias_model, R=np.eye(3) * c.rest_noise**2)
            self.rest_updates += 1
        ekf.x[0, 0] = wrap(float(ekf.x[0, 0]))
        ekf.x[2, 0] = wrap(float(ekf.x[2, 0]))

    def angles(self) -> tuple[float, float, float]:
        x = self.ekf.x
        return float(x[0, 0]), float(x[1, 0]), float(x[2, 0])

    def bias(self) -> Vec3:
        return np.asarray(self.ekf.x[3:6, 0], dtype=np.float64).copy()

    def covariance(self) -> np.ndarray:
        return np.asarray(self.ekf.P).copy()


PLUGINS = [AttitudeEkf]
