"""Roll / pitch / yaw-rate from the MPU6050 with a complementary filter (plugin ``attitude-complementary``).

Each sample: integrate the bias-corrected gyro through the Euler kinematics, then pull roll and
pitch towards the accelerometer's gravity direction with gain ``dt / (time_constant_s + dt)``
(a first-order high-pass on the gyro path and low-pass on the accelerometer path, crossing at
``1 / (2 pi time_constant_s)`` Hz). The correction is skipped while the specific force differs
from g by more than ``accel_gate`` (the robot is accelerating or bumping). Yaw is the integrated
heading (it drifts: there is no magnetometer in a trench). While the robot is still, the bias is
the running mean of the gyro over the still episode (seeded with the detector's window mean), a
plain average up to ``bias_averaging_s`` of samples and an exponential average beyond, so that it
follows temperature drift over long stops.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import Field
from trenchbot.plugins.perception.attitude_common import (
    GRAVITY,
    AttitudeConfig,
    AttitudeFilterBase,
    Vec3,
    accel_roll_pitch,
    euler_rate_matrix,
    wrap,
)


class AttitudeComplementary(AttitudeFilterBase):
    """IMU attitude (roll, pitch, yaw-rate) by a complementary filter, with gyro bias learnt at rest."""

    name: ClassVar[str] = "attitude-complementary"

    class Config(AttitudeConfig):
        time_constant_s: float = Field(1.0, gt=0, description="gyro/accelerometer crossover time constant")
        bias_averaging_s: float = Field(10.0, gt=0, description="longest averaging span of the bias at rest")

    config: Config

    def reset_state(self) -> None:
        self.roll = 0.0
        self.pitch = 0.0
        self.yaw = 0.0
        self._bias = self.base_from_imu @ np.asarray(self.config.initial_gyro_bias, dtype=np.float64)
        self._episode_count = 0  # samples averaged in the current still episode (0 = moving)

    def step(self, stamp: float, dt: float, gyro: Vec3, accel: Vec3, first: bool, still_gyro: Vec3 | None) -> None:
        c = self.config
        if still_gyro is None:
            self._episode_count = 0
        elif self._episode_count == 0:
            self._bias = still_gyro.copy()
            self._episode_count = max(1, round(c.rest_window_s / dt)) if dt > 0 else 1
            self.rest_updates += 1
        else:
            cap = max(1, round(c.bias_averaging_s / dt)) if dt > 0 else self._episode_count + 1
            self._episode_count = min(self._episode_count + 1, cap)
            self._bias = self._bias + (gyro - self._bias) / self._episode_count
            self.rest_updates += 1
        accel_ok = abs(float(np.linalg.norm(accel)) - GRAVITY) <= c.accel_gate
        if first:
            if accel_ok:
                self.roll, self.pitch = accel_roll_pitch(accel)
            return
        rates = euler_rate_matrix(self.roll, self.pitch) @ (gyro - self._bias)
        self.roll = wrap(self.roll + rates[0] * dt)
        self.pitch = self.pitch + rates[1] * dt
        self.yaw = wrap(self.yaw + rates[2] * dt)
        if not accel_ok:
            self.gated += 1
            return
        roll_acc, pitch_acc = accel_roll_pitch(accel)
        k = dt / (c.time_constant_s + dt)
        self.roll = wrap(self.roll + k * wrap(roll_acc - self.roll))
        self.pitch = max(-math.pi / 2 + 1e-3, min(math.pi / 2 - 1e-3, self.pitch + k * (pitch_acc - self.pitch)))

    def angles(self) -> tuple[float, float, float]:
        return self.roll, self.pitch, self.yaw

    def bias(self) -> Vec3:
        return self._bias


PLUGINS = [AttitudeComplementary]
