"""IMU handling for the SLAM front end: attitude (roll, pitch) for the tilt test and yaw increments.

:class:`ImuTracker` keeps a complementary filter (gyro integration, corrected towards the
accelerometer's gravity direction while the specific force is close to 1 g) and the recent raw
samples, so that the front end can ask for

- ``attitude()``: the current rotation base -> level frame (3x3) for the AAE of paper eq. 10;
- ``yaw_delta(t0, t1)``: the heading change between two stamps from the gyro, pre-integrated with
  :class:`trenchbot.plugins.perception.preintegration.ImuPreintegrator` (Forster et al.), and its
  variance, for the IMU factor between keyframes.

The gyro bias is taken from an :class:`AttitudeEstimate` when a perception stage publishes one,
otherwise estimated from the first ``bias_window_s`` of data if the robot is at rest then.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from trenchbot.core.messages import AttitudeEstimate, ImuSample
from trenchbot.plugins.perception import so3
from trenchbot.plugins.perception.preintegration import ImuPreintegrator

GRAVITY = 9.80665


def tilt_angle(r0: np.ndarray, r1: np.ndarray) -> float:
    """Angle (rad) between the up-axes of two attitudes: the tilt change, blind to yaw."""
    up0 = r0.T @ np.array([0.0, 0.0, 1.0])
    up1 = r1.T @ np.array([0.0, 0.0, 1.0])
    return float(math.acos(max(-1.0, min(1.0, float(up0 @ up1)))))


def rotation_angle(r0: np.ndarray, r1: np.ndarray) -> float:
    """Angle (rad) of the full 3D rotation r0^T r1 (yaw included)."""
    return float(np.linalg.norm(so3.log(r0.T @ r1)))


class ImuTracker:
    def __init__(
        self,
        *,
        base_from_imu: np.ndarray | None = None,
        gain: float = 0.02,
        buffer_s: float = 30.0,
        bias_window_s: float = 0.5,
    ) -> None:
        self.base_from_imu = np.eye(3) if base_from_imu is None else np.asarray(base_from_imu, float)
        self.gain = gain
        self.buffer_s = buffer_s
        self.bias_window_s = bias_window_s
        self.rotation = np.eye(3)  # base -> level world
        self.samples: list[ImuSample] = []
        self.stamps: list[float] = []
        self.headings: list[float] = []  # unwrapped level-frame heading after each sample
        self.gyro_bias = np.zeros(3)
        self.bias_source = "none"
        self._last_t: float | None = None
        self._initialised = False
        self._warmup: list[ImuSample] = []
        self.count = 0
        self.rejected = 0

    @property
    def active(self) -> bool:
        return self.count > 0

    def add_attitude(self, estimate: AttitudeEstimate) -> None:
        """An attitude filter's output overrides our roll/pitch and supplies the gyro bias."""
        a = estimate.attitude
        self.rotation = _from_rpy(a.roll, a.pitch, so3.yaw_of(self.rotation))
        self.gyro_bias = np.asarray(estimate.gyro_bias, dtype=np.float64)
        self.bias_source = "attitude-estimate"
        self._initialised = True

    def add(self, sample: ImuSample) -> bool:
        """Feed one sample; False (and counted) when it is non-finite or older than the last one."""
        w = np.asarray(sample.angular_velocity, dtype=np.float64)
        f = np.asarray(sample.linear_acceleration, dtype=np.float64)
        t = float(sample.header.stamp)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(f)) and math.isfinite(t)) or (
            self._last_t is not None and t < self._last_t
        ):
            self.rejected += 1
            return False
        self.count += 1
        if len(self.stamps) > 4096 and self.stamps[0] < t - self.buffer_s:
            cut = bisect.bisect_left(self.stamps, t - self.buffer_s)
            del self.samples[:cut], self.stamps[:cut], self.headings[:cut]
        w = self.base_from_imu @ w
        f = self.base_from_imu @ f
        if not self._initialised:
            self._warmup.append(sample)
            if t - self._warmup[0].header.stamp >= self.bias_window_s:
                self._initialise()
        if sample.orientation is not None:
            o = sample.orientation
            self.rotation = _from_rpy(o.roll, o.pitch, o.yaw)
        elif self._last_t is not None:
            dt = t - self._last_t
            if 0 < dt < 0.5:
                self.rotation = self.rotation @ so3.exp((w - self.gyro_bias) * dt)
                norm = float(np.linalg.norm(f))
                if abs(norm - GRAVITY) < 0.1 * GRAVITY:
                    self._correct_tilt(f / norm)
        self._last_t = t
        heading = so3.yaw_of(self.rotation)
        if self.headings:
            heading = self.headings[-1] + math.remainder(heading - self.headings[-1], 2 * math.pi)
        self.samples.append(sample)
        self.stamps.append(t)
        self.headings.append(heading)
        return True

    def _initialise(self) -> None:
        gyros = np.array([self.base_from_imu @ np.asarray(s.angular_velocity) for s in self._warmup])
        accels = np.array([self.base_from_imu @ np.asarray(s.linear_acceleration) for s in self._warmup])
        if gyros.std(axis=0).max() < 0.02 and accels.std(axis=0).max() < 0.3:
            self.gyro_bias = gyros.mean(axis=0)
            self.bias_source = "rest at start"
        mean_f = accels.mean(axis=0)
        if np.linalg.norm(mean_f) > 1e-3:
            roll = math.atan2(mean_f[1], mean_f[2])
            pitch = math.atan2(-mean_f[0], math.hypot(mean_f[1], mean_f[2]))
            self.rotation = _from_rpy(roll, pitch, so3.yaw_of(self.rotation))
        self._initialised = True
        self._warmup = []

    def _correct_tilt(self, up_body: np.ndarray) -> None:
        """Rotate a fraction ``gain`` of the way so that the body's measured up matches world up."""
        predicted = self.rotation.T @ np.array([0.0, 0.0, 1.0])
        axis = np.cross(predicted, up_body)
        s = float(np.linalg.norm(axis))
        if s < 1e-9:
            return
        angle = math.asin(min(1.0, s))
        self.rotation = self.rotation @ so3.exp(-axis / s * angle * self.gain)

    def attitude(self) -> np.ndarray:
        return self.rotation.copy()

    def covers(self, t0: float, t1: float, slack: float = 0.05) -> bool:
        return bool(self.stamps) and self.stamps[0] <= t0 + slack and self.stamps[-1] >= t1 - slack

    def heading_delta(self, t0: float, t1: float) -> float | None:
        """Level-frame heading change between two stamps from the filter's history (cheap)."""
        if not self.covers(t0, t1):
            return None
        h = np.interp([t0, t1], self.stamps, self.headings)
        return float(h[1] - h[0])

    def preintegrate(self, t0: float, t1: float) -> ImuPreintegrator | None:
        """Forster pre-integration of the samples over [t0, t1], or None without IMU coverage."""
        if not self.covers(t0, t1) or t1 <= t0:
            return None
        lo = max(0, bisect.bisect_right(self.stamps, t0) - 1)
        hi = bisect.bisect_right(self.stamps, t1)
        try:
            return ImuPreintegrator.between(
                self.samples[lo:hi], t0, t1, gyro_bias=self.gyro_bias, base_from_imu=self.base_from_imu
            )
        except Exception:  # a gap or bad sample: no IMU factor for this interval
            return None

    def yaw_delta(self, t0: float, t1: float) -> tuple[float, float] | None:
        """(heading change, variance) between two stamps by pre-integration, or None."""
        pre = self.preintegrate(t0, t1)
        if pre is None:
            return None
        var = float(pre.covariance[2, 2]) + (2e-3 * (t1 - t0)) ** 2  # + bias drift allowance
        return pre.delta_yaw(), var


def _from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
