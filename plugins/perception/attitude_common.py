"""What both attitude filters share: tilt from gravity, Euler kinematics, rest detection, parameters.

Conventions (REP-103, ``trenchbot.core.messages.Attitude``): roll about +x, pitch about +y
(positive = nose down), yaw about +z, intrinsic Z-Y-X. The IMU reports the specific force, so a
resting, level IMU reads ``(0, 0, +g)``; tilted by (roll, pitch) it reads
``g * (-sin(pitch), cos(pitch) sin(roll), cos(pitch) cos(roll))``.

Gyro bias at rest: the MPU6050's zero-rate offset (up to +-20 deg/s per the datasheet, a few deg/s
in practice, drifting with temperature) dwarfs every other error. When the robot stands still the
gyro should read zero, so its mean over a still window *is* the bias. "Still" means: the wheel
odometry (when the profile has it) reports no motion, the gyro's spread over ``rest_window_s`` is
below ``rest_gyro_std``, the accelerometer's magnitude stays within ``rest_accel_tol`` of g and its
direction is steady. The filters emit an ``AttitudeEstimate`` (frame ``base_link``) per IMU sample
(or every ``output_every`` samples) with the bias they hold.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from pydantic import Field
from trenchbot.core.errors import PerceptionError
from trenchbot.core.kinds import Perception
from trenchbot.core.messages import Attitude, AttitudeEstimate, Header, ImuSample, Message, WheelOdometry
from trenchbot.core.plugin import PluginConfig

GRAVITY = 9.80665

Vec3 = npt.NDArray[np.float64]


def accel_roll_pitch(accel: npt.ArrayLike) -> tuple[float, float]:
    """(roll, pitch) of the gravity direction in a specific-force reading (body frame)."""
    ax, ay, az = (float(v) for v in np.asarray(accel, dtype=np.float64).reshape(3))
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    return roll, pitch


def euler_rate_matrix(roll: float, pitch: float) -> npt.NDArray[np.float64]:
    """E with (roll, pitch, yaw)_dot = E @ omega_body (Z-Y-X Euler angles)."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < 1e-6:
        raise PerceptionError(f"attitude: pitch {math.degrees(pitch):.1f} deg is at the Euler singularity")
    tp = math.tan(pitch)
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def expected_specific_force(roll: float, pitch: float) -> Vec3:
    """What a resting IMU reads at this tilt."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return GRAVITY * np.array([-sp, cp * sr, cp * cr])


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class RestDetector:
    """Decides from a sliding window of IMU samples (and odometry) whether the robot is still."""

    def __init__(
        self,
        window_s: float,
        gyro_std: float,
        accel_tol: float,
        accel_std: float,
        odometry_speed: float,
        odometry_timeout_s: float,
    ) -> None:
        self.window_s = window_s
        self.gyro_std = gyro_std
        self.accel_tol = accel_tol
        self.accel_std = accel_std
        self.odometry_speed = odometry_speed
        self.odometry_timeout_s = odometry_timeout_s
        self._samples: deque[tuple[float, Vec3, Vec3]] = deque()
        self._odometry: WheelOdometry | None = None

    def add_odometry(self, odometry: WheelOdometry) -> None:
        self._odometry = odometry

    def add(self, stamp: float, gyro: Vec3, accel: Vec3) -> None:
        self._samples.append((stamp, gyro, accel))
        while self._samples and self._samples[0][0] < stamp - self.window_s:
            self._samples.popleft()

    def odometry_says_moving(self, stamp: float) -> bool | None:
        """True/False from recent wheel odometry, None when there is none."""
        odo = self._odometry
        if odo is None or abs(stamp - odo.header.stamp) > self.odometry_timeout_s:
            return None
        return abs(odo.linear) > self.odometry_speed or abs(odo.angular) > self.odometry_speed

    def still_mean_gyro(self, stamp: float) -> Vec3 | None:
        """Mean gyro over the window if the robot has been still for all of it, else None."""
        if len(self._samples) < 5 or self._samples[-1][0] - self._samples[0][0] < 0.9 * self.window_s:
            return None
        if self.odometry_says_moving(stamp):
            return None
        gyro = np.array([s[1] for s in self._samples])
        accel = np.array([s[2] for s in self._samples])
        if np.any(gyro.std(axis=0) > self.gyro_std):
            return None
        norms = np.linalg.norm(accel, axis=1)
        if np.any(np.abs(norms - GRAVITY) > self.accel_tol) or np.any(accel.std(axis=0) > self.accel_std):
            return None
        return np.asarray(gyro.mean(axis=0), dtype=np.float64)


class AttitudeConfig(PluginConfig):
    imu: str = Field("imu", description="robot mount name of the IMU (its rotation maps IMU axes to base_link)")
    frame_id: str = Field("base_link", description="frame id of the emitted estimates")
    output_every: int = Field(1, ge=1, description="emit an estimate every N IMU samples")
    initial_gyro_bias: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="rad/s, IMU frame")
    accel_gate: float = Field(
        1.5, gt=0, description="skip the gravity correction when |accel| differs from g by more (m/s^2)"
    )
    max_gap_s: float = Field(0.5, gt=0, description="a longer gap in the IMU stream restarts integration")
    estimate_bias: bool = Field(True, description="estimate the gyro bias while the robot is still")
    rest_window_s: float = Field(0.5, gt=0, description="how long the robot must be still to learn the bias")
    rest_gyro_std: float = Field(0.01, gt=0, description="rad/s: max gyro spread over the window at rest")
    rest_accel_tol: float = Field(0.3, gt=0, description="m/s^2: max | |accel| - g | at rest")
    rest_accel_std: float = Field(0.1, gt=0, description="m/s^2: max accel spread at rest")
    rest_odometry_speed: float = Field(0.005, gt=0, description="odometry |v| (m/s) or |w| (rad/s) below = still")


class AttitudeFilterBase(Perception):
    """Plumbing shared by the filters: inputs, mount rotation, rest detection, output."""

    inputs: ClassVar[tuple[type, ...]] = (ImuSample, WheelOdometry)
    outputs: ClassVar[tuple[type, ...]] = (AttitudeEstimate,)
    config: AttitudeConfig

    def on_configure(self) -> None:
        c = self.config
        self.base_from_imu = self.context.robot.mount(c.imu).transform().attitude.as_matrix()
        self.rest = RestDetector(
            c.rest_window_s, c.rest_gyro_std, c.rest_accel_tol, c.rest_accel_std,
            c.rest_odometry_speed, odometry_timeout_s=0.5,
        )
        self.samples = 0
        self.rest_updates = 0
        self.gated = 0
        self.restarts = 0
        self.last_stamp: float | None = None
        self.last_estimate: AttitudeEstimate | None = None
        self.reset_state()

    def reset_state(self) -> None:
        raise NotImplementedError

    def process(self, message: Message) -> Sequence[Message]:
        if isinstance(message, WheelOdometry):
            self.rest.add_odometry(message)
            return []
        if not isinstance(message, ImuSample):
            return []
        estimate = self.update(message)
        self.samples += 1
        if estimate is None or self.samples % self.config.output_every:
            return []
        return [estimate]

    def update(self, sample: ImuSample) -> AttitudeEstimate | None:
        gyro_imu = np.asarray(sample.angular_velocity, dtype=np.float64)
        accel_imu = np.asarray(sample.linear_acceleration, dtype=np.float64)
        if gyro_imu.shape != (3,) or accel_imu.shape != (3,) or not (
            np.all(np.isfinite(gyro_imu)) and np.all(np.isfinite(accel_imu))
        ):
            raise PerceptionError(
                f"{self.instance_id}: IMU sample at t={sample.header.stamp} ({sample.header.frame_id!r}) "
                f"is malformed or non-finite: gyro={sample.angular_velocity} accel={sample.linear_acceleration}"
            )
        stamp = float(sample.header.stamp)
        gyro = self.base_from_imu @ gyro_imu
        accel = self.base_from_imu @ accel_imu
        if self.last_stamp is not None and stamp < self.last_stamp:
            raise PerceptionError(
                f"{self.instance_id}: IMU sample at t={stamp:.6f} is older than the previous one "
                f"(t={self.last_stamp:.6f})"
            )
        first = self.last_stamp is None
        dt = 0.0 if first else stamp - float(self.last_stamp)  # type: ignore[arg-type]
        if dt > self.config.max_gap_s:
            self.restarts += 1
            first, dt = True, 0.0
        self.last_stamp = stamp
        self.rest.add(stamp, gyro, accel)
        still_gyro = self.rest.still_mean_gyro(stamp) if self.config.estimate_bias else None
        self.step(stamp, dt, gyro, accel, first, still_gyro)
        roll, pitch, yaw = self.angles()
        bias = self.bias()
        rates = euler_rate_matrix(roll, pitch) @ (gyro - bias)
        # Report the bias in the IMU's own axes, as the sensor has it.
        bias_imu = self.base_from_imu.T @ bias
        estimate = AttitudeEstimate(
            Header(stamp, self.config.frame_id),
            Attitude(roll, pitch, yaw),
            float(rates[2]),
            (float(bias_imu[0]), float(bias_imu[1]), float(bias_imu[2])),
        )
        self.last_estimate = estimate
        return estimate

    def step(self, stamp: float, dt: float, gyro: Vec3, accel: Vec3, first: bool, still_gyro: Vec3 | None) -> None:
        raise NotImplementedError

    def angles(self) -> tuple[float, float, float]:
        raise NotImplementedError

    def bias(self) -> Vec3:
        raise NotImplementedError

    def stats(self) -> dict[str, Any]:
        return {"samples": self.samples, "rest_updates": self.rest_updates, "gated": self.gated,
                "restarts": self.restarts}
