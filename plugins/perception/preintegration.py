"""IMU pre-integration between two times (Forster et al., "On-Manifold Preintegration", TRO 2017).

The SLAM back end (paper section 3.3) puts one residual block between adjacent keyframes i and j:
the relative pose from scan registration is the measurement, and the IMU pre-integration between
the same two stamps is the prediction. This module computes that prediction.

Usage::

    from trenchbot.plugins.perception.preintegration import ImuPreintegrator

    pre = ImuPreintegrator(gyro_bias=attitude.gyro_bias)   # biases from an attitude filter at rest
    pre.reset(t_i)                                          # keyframe i
    for sample in imu_samples:                              # ImuSample, stamp order
        pre.add(sample)
    pre.integrate_to(t_j)                                   # close the interval exactly at keyframe j

    pre.delta_rotation      # 3x3, rotation of body(j) in body(i)
    pre.delta_velocity      # 3,  in body(i), gravity NOT removed (Forster's Delta v_ij)
    pre.delta_position      # 3,  in body(i), gravity NOT removed
    pre.rotation_angle()    # |Log(Delta R_ij)| rad: the AAE of paper eq. 10 between i and j
    pre.delta_yaw()         # heading change, rad
    pre.covariance          # 9x9 over [dphi, dv, dp]
    pre.predict(R_i, v_i, p_i) -> (R_j, v_j, p_j)       # world frame, gravity (0, 0, -g) applied

or in one call: ``ImuPreintegrator.between(samples, t_i, t_j, gyro_bias=...)``.

Conventions and choices:

- Samples are ``trenchbot.core.messages.ImuSample`` in the IMU frame (specific force: a resting,
  level IMU reads +g on z). ``base_from_imu`` rotates them into the body (``base_link``) frame;
  :meth:`ImuPreintegrator.from_mount` builds it from the robot profile's ``imu`` mount. The lever
  arm is ignored (centripetal terms are below the MPU6050's noise at crawler turn rates).
- Each sample is held constant from its stamp until the next sample (zero-order hold); the first
  sample after :meth:`reset` also covers the gap back to the reset time. :meth:`integrate_to`
  extends the last held sample to an arbitrary time, so that intervals end exactly on keyframes.
- Biases are given in the IMU's own axes, as the sensor has them and as
  ``AttitudeEstimate.gyro_bias`` reports them; they are rotated with ``base_from_imu`` before
  being subtracted. Biases are fixed during one interval; :meth:`corrected` gives the first-order update of the
  deltas for a bias change (Forster eqs. 44), so an optimiser need not re-integrate.
- Noise densities default to an MPU6050 at 200 Hz (datasheet: 0.005 deg/s/sqrt(Hz) gyro,
  400 ug/sqrt(Hz) accel), doubled for vibration on a crawler.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import Attitude, ImuSample
from trenchbot.plugins.perception import so3

GRAVITY = 9.80665
GRAVITY_VECTOR = np.array([0.0, 0.0, -GRAVITY])

DEFAULT_GYRO_NOISE = 2.0 * math.radians(0.005)  # rad/s/sqrt(Hz)
DEFAULT_ACCEL_NOISE = 2.0 * 400e-6 * GRAVITY  # m/s^2/sqrt(Hz)

Vec3 = npt.NDArray[np.float64]
Mat3 = npt.NDArray[np.float64]


@dataclass(slots=True)
class BiasJacobians:
    """Derivatives of the deltas with respect to the gyro (g) and accelerometer (a) biases."""

    rotation_gyro: Mat3 = field(default_factory=lambda: np.zeros((3, 3)))
    velocity_gyro: Mat3 = field(default_factory=lambda: np.zeros((3, 3)))
    velocity_accel: Mat3 = field(default_factory=lambda: np.zeros((3, 3)))
    position_gyro: Mat3 = field(default_factory=lambda: np.zeros((3, 3)))
    position_accel: Mat3 = field(default_factory=lambda: np.zeros((3, 3)))


class ImuPreintegrator:
    """Accumulates IMU samples between two times into relative rotation, velocity and position."""

    def __init__(
        self,
        *,
        gyro_bias: npt.ArrayLike = (0.0, 0.0, 0.0),
        accel_bias: npt.ArrayLike = (0.0, 0.0, 0.0),
        gyro_noise_density: float = DEFAULT_GYRO_NOISE,
        accel_noise_density: float = DEFAULT_ACCEL_NOISE,
        base_from_imu: npt.ArrayLike | None = None,
        max_gap_s: float = 0.5,
        start_time: float | None = None,
    ) -> None:
        self.base_from_imu: Mat3 = np.eye(3) if base_from_imu is None else np.asarray(base_from_imu, float)
        if self.base_from_imu.shape != (3, 3):
            raise PerceptionError(f"ImuPreintegrator: base_from_imu must be 3x3, got {self.base_from_imu.shape}")
        self.gyro_noise_density = float(gyro_noise_density)
        self.accel_noise_density = float(accel_noise_density)
        self.max_gap_s = float(max_gap_s)
        self.gyro_bias: Vec3 = np.zeros(3)
        self.accel_bias: Vec3 = np.zeros(3)
        self.reset(start_time, gyro_bias=gyro_bias, accel_bias=accel_bias)

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_mount(cls, mount: object, **kwargs: object) -> ImuPreintegrator:
        """Build with ``base_from_imu`` from a ``RobotSpec.mount("imu")`` (anything with ``transform()``)."""
        transform = mount.transform()  # type: ignore[attr-defined]
        return cls(base_from_imu=transform.attitude.as_matrix(), **kwargs)  # type: ignore[arg-type]

    @classmethod
    def between(
        cls, samples: Iterable[ImuSample], t_start: float, t_end: float, **kwargs: object
    ) -> ImuPreintegrator:
        """Pre-integrate ``samples`` over [t_start, t_end]; samples outside are used only to hold values.

        The sample in force at ``t_start`` (the last one stamped at or before it) is held from
        ``t_start``; samples stamped after ``t_end`` are ignored.
        """
        if t_end < t_start:
            raise PerceptionError(f"ImuPreintegrator.between: t_end {t_end} is before t_start {t_start}")
        pre = cls(start_time=t_start, **kwargs)  # type: ignore[arg-type]
        held: ImuSample | None = None
        for sample in samples:
            stamp = sample.header.stamp
            if stamp <= t_start:
                held = sample
                continue
            if stamp > t_end:
                break
            if held is not None:
                pre.hold(held)
                held = None
            pre.add(sample)
        if held is not None:
            pre.hold(held)
        pre.integrate_to(t_end)
        return pre

    def reset(
        self,
        start_time: float | None = None,
        *,
        gyro_bias: npt.ArrayLike | None = None,
        accel_bias: npt.ArrayLike | None = None,
    ) -> None:
        """Start a new interval at ``start_time`` (or at the next sample's stamp when None).

        The last held sample, if any, keeps being held, so consecutive intervals tile time
        without losing the measurement that spans the boundary.
        """
        if gyro_bias is not None:
            self.gyro_bias = np.asarray(gyro_bias, dtype=np.float64).reshape(3).copy()
        if accel_bias is not None:
            self.accel_bias = np.asarray(accel_bias, dtype=np.float64).reshape(3).copy()
        self.start_time: float | None = start_time
        self.time: float | None = start_time
        self.delta_rotation: Mat3 = np.eye(3)
        self.delta_velocity: Vec3 = np.zeros(3)
        self.delta_position: Vec3 = np.zeros(3)
        self.covariance = np.zeros((9, 9))
        self.jacobians = BiasJacobians()
        self.sample_count = 0
        self._steps = 0
        if not hasattr(self, "_held"):
            self._held: tuple[Vec3, Vec3] | None = None

    # ------------------------------------------------------------------ feeding

    @property
    def delta_time(self) -> float:
        """Length of the integrated interval (s)."""
        if self.start_time is None or self.time is None:
            return 0.0
        return self.time - self.start_time

    def hold(self, sample: ImuSample) -> None:
        """Make ``sample`` the measurement in force from now on, without integrating anything."""
        self._held = self._body_measurement(sample)

    def add(self, sample: ImuSample) -> None:
        """Integrate the held measurement up to ``sample``'s stamp, then hold ``sample``."""
        stamp = float(sample.header.stamp)
        if self.time is not None and stamp < self.time - 1e-9:
            raise PerceptionError(
                f"ImuPreintegrator: IMU sample at t={stamp:.6f} is older than the integrated time "
                f"t={self.time:.6f} (samples must come in stamp order)"
            )
        measurement = self._body_measurement(sample)
        if self.time is None:
            self.start_time = self.time = stamp
        elif self._held is None:
            # No measurement before this one: it also covers the gap back to the start time.
            self._held = measurement
        self.integrate_to(stamp)
        self._held = measurement
        self.sample_count += 1

    def integrate_to(self, t: float) -> None:
        """Extend the held measurement to time ``t`` (no-op when ``t`` is the current time)."""
        if self.time is None:
            self.start_time = self.time = float(t)
            return
        dt = float(t) - self.time
        if dt < -1e-9:
            raise PerceptionError(
                f"ImuPreintegrator: cannot integrate back to t={t:.6f} from t={self.time:.6f}"
            )
        if dt <= 0.0:
            return
        if self._held is None:
            raise PerceptionError(
                f"ImuPreintegrator: no IMU sample to integrate from t={self.time:.6f} to t={t:.6f}"
            )
        if dt > self.max_gap_s:
            raise PerceptionError(
                f"ImuPreintegrator: gap of {dt:.3f} s in the IMU stream at t={self.time:.6f} "
                f"exceeds max_gap_s={self.max_gap_s} s"
            )
        omega, accel = self._held
        self.integrate_measurement(omega, accel, dt)
        self.time = float(t)

    def integrate_measurement(self, omega: npt.ArrayLike, accel: npt.ArrayLike, dt: float) -> None:
        """One step with a body-frame rate (rad/s) and specific force (m/s^2) held for ``dt`` s.

        Low-level: does not move :attr:`time`. The (IMU-frame) biases, rotated to the body, are
        subtracted here.
        """
        w = np.asarray(omega, dtype=np.float64) - self.base_from_imu @ self.gyro_bias
        a = np.asarray(accel, dtype=np.float64) - self.base_from_imu @ self.accel_bias
        r = self.delta_rotation
        step = so3.exp(w * dt)
        jr = so3.right_jacobian(w * dt)
        ra_hat = r @ so3.hat(a)
        j = self.jacobians

        # Covariance (Forster eq. 63) with discrete-time noise from the densities.
        a_mat = np.eye(9)
        a_mat[0:3, 0:3] = step.T
        a_mat[3:6, 0:3] = -ra_hat * dt
        a_mat[6:9, 0:3] = -0.5 * ra_hat * dt * dt
        a_mat[6:9, 3:6] = np.eye(3) * dt
        b_gyro = np.zeros((9, 3))
        b_gyro[0:3] = jr * dt
        b_accel = np.zeros((9, 3))
        b_accel[3:6] = r * dt
        b_accel[6:9] = 0.5 * r * dt * dt
        gyro_var = self.gyro_noise_density**2 / dt
        accel_var = self.accel_noise_density**2 / dt
        self.covariance = (
            a_mat @ self.covariance @ a_mat.T
            + gyro_var * (b_gyro @ b_gyro.T)
            + accel_var * (b_accel @ b_accel.T)
        )

        # Bias Jacobians (Forster appendix B), position before velocity before rotation.
        j.position_accel = j.position_accel + j.velocity_accel * dt - 0.5 * r * dt * dt
        j.position_gyro = j.position_gyro + j.velocity_gyro * dt - 0.5 * ra_hat @ j.rotation_gyro * dt * dt
        j.velocity_accel = j.velocity_accel - r * dt
        j.velocity_gyro = j.velocity_gyro - ra_hat @ j.rotation_gyro * dt
        j.rotation_gyro = step.T @ j.rotation_gyro - jr * dt

        # Means.
        ra = r @ a
        self.delta_position = self.delta_position + self.delta_velocity * dt + 0.5 * ra * dt * dt
        self.delta_velocity = self.delta_velocity + ra * dt
        self._steps += 1
        self.delta_rotation = so3.normalize(r @ step) if self._steps % 64 == 0 else r @ step

    def _body_measurement(self, sample: ImuSample) -> tuple[Vec3, Vec3]:
        omega = np.asarray(sample.angular_velocity, dtype=np.float64)
        accel = np.asarray(sample.linear_acceleration, dtype=np.float64)
        if omega.shape != (3,) or accel.shape != (3,) or not (np.all(np.isfinite(omega)) and np.all(np.isfinite(accel))):
            raise PerceptionError(
                f"ImuPreintegrator: IMU sample at t={sample.header.stamp} ({sample.header.frame_id!r}) "
                f"has a non-finite or malformed reading: gyro={sample.angular_velocity}, "
                f"accel={sample.linear_acceleration}"
            )
        return self.base_from_imu @ omega, self.base_from_imu @ accel

    # ------------------------------------------------------------------ results

    def rotation_angle(self) -> float:
        """|Log(Delta R)| (rad): the angle of the relative rotation, as in the paper's AAE (eq. 10)."""
        return float(np.linalg.norm(so3.log(self.delta_rotation)))

    def delta_yaw(self) -> float:
        """Heading change over the interval (rad, Z-Y-X yaw of Delta R)."""
        return so3.yaw_of(self.delta_rotation)

    def delta_attitude(self) -> Attitude:
        """Delta R as roll, pitch, yaw."""
        return Attitude(*so3.roll_pitch_yaw(self.delta_rotation))

    def corrected(
        self, gyro_bias: npt.ArrayLike, accel_bias: npt.ArrayLike | None = None
    ) -> tuple[Mat3, Vec3, Vec3]:
        """(Delta R, Delta v, Delta p) for new bias estimates (IMU axes), to first order, without re-integrating."""
        dbg = self.base_from_imu @ (np.asarray(gyro_bias, dtype=np.float64).reshape(3) - self.gyro_bias)
        new_accel = self.accel_bias if accel_bias is None else np.asarray(accel_bias, dtype=np.float64).reshape(3)
        dba = self.base_from_imu @ (new_accel - self.accel_bias)
        j = self.jacobians
        rotation = self.delta_rotation @ so3.exp(j.rotation_gyro @ dbg)
        velocity = self.delta_velocity + j.velocity_gyro @ dbg + j.velocity_accel @ dba
        position = self.delta_position + j.position_gyro @ dbg + j.position_accel @ dba
        return rotation, velocity, position

    def predict(
        self, rotation_i: npt.ArrayLike, velocity_i: npt.ArrayLike, position_i: npt.ArrayLike
    ) -> tuple[Mat3, Vec3, Vec3]:
        """State at the end of the interval from the state at its start (world frame, z up)."""
        r_i = np.asarray(rotation_i, dtype=np.float64).reshape(3, 3)
        v_i = np.asarray(velocity_i, dtype=np.float64).reshape(3)
        p_i = np.asarray(position_i, dtype=np.float64).reshape(3)
        dt = self.delta_time
        r_j = r_i @ self.delta_rotation
        v_j = v_i + GRAVITY_VECTOR * dt + r_i @ self.delta_velocity
        p_j = p_i + v_i * dt + 0.5 * GRAVITY_VECTOR * dt * dt + r_i @ self.delta_position
        return r_j, v_j, p_j

    def residual(
        self,
        rotation_i: npt.ArrayLike,
        velocity_i: npt.ArrayLike,
        position_i: npt.ArrayLike,
        rotation_j: npt.ArrayLike,
        velocity_j: npt.ArrayLike,
        position_j: npt.ArrayLike,
    ) -> npt.NDArray[np.float64]:
        """9-vector [r_dR, r_dv, r_dp] (Forster eq. 45) of two states against this pre-integration."""
        r_i = np.asarray(rotation_i, dtype=np.float64).reshape(3, 3)
        r_j = np.asarray(rotation_j, dtype=np.float64).reshape(3, 3)
        v_i = np.asarray(velocity_i, dtype=np.float64).reshape(3)
        v_j = np.asarray(velocity_j, dtype=np.float64).reshape(3)
        p_i = np.asarray(position_i, dtype=np.float64).reshape(3)
        p_j = np.asarray(position_j, dtype=np.float64).reshape(3)
        dt = self.delta_time
        r_rot = so3.log(self.delta_rotation.T @ r_i.T @ r_j)
        r_vel = r_i.T @ (v_j - v_i - GRAVITY_VECTOR * dt) - self.delta_velocity
        r_pos = r_i.T @ (p_j - p_i - v_i * dt - 0.5 * GRAVITY_VECTOR * dt * dt) - self.delta_position
        return np.concatenate([r_rot, r_vel, r_pos])

    def __repr__(self) -> str:
        return (
            f"<ImuPreintegrator dt={self.delta_time:.3f}s samples={self.sample_count} "
            f"angle={math.degrees(self.rotation_angle()):.2f}deg>"
        )
