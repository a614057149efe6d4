"""LIDAR de-skew: per-beam motion correction over one revolution from the IMU and wheel odometry.

An RPLIDAR revolution takes ~0.1 s; a crawler turning at 1 rad/s turns 5.7 deg in that time, so
the last beams of a raw scan are drawn from a different pose than the first (the paper's "angle
de-distortion of the laser point", section 3.3). This stage moves every beam into the pose at the
scan's reference time.

- Beam ``i`` was measured at ``t_i = stamp + (i - i_ref) * time_increment``; ``i_ref = 0`` when
  the stamp marks the first beam (``stamp_at: first_beam``, ROS sensor_msgs convention) or the
  last beam (``last_beam``). Without ``time_increment``, ``scan_time / beams`` is used.
- The planar motion of ``base_link`` comes from the yaw rate (the gyro's z in base axes, minus the
  bias from the latest ``AttitudeEstimate``: tracks slip, so odometry's angular rate is only the
  fallback) and the forward speed from ``WheelOdometry``; each is held from its sample until the
  next (the latest values are held beyond the newest sample: constant-velocity extrapolation).
  The pose relative to the reference time is integrated on a 1 ms grid and interpolated per beam.
- Each return is moved into ``base_link`` at its own time, then into the reference-time
  ``base_link`` and back into the LIDAR frame (mount ``lidar``), then binned again into the same
  slots (nearest return per slot, with its intensity). The output is a ``LaserScan`` in
  ``output_frame`` (``laser_deskewed``), same stamp and layout, ``time_increment = 0``.
- With no motion data at all the scan passes through unchanged (re-framed) and ``passthrough``
  counts it.

Put ``scan-fusion`` behind it with ``lidar_frame: laser_deskewed``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field
from trenchbot.core.kinds import Perception
from trenchbot.core.messages import AttitudeEstimate, Header, ImuSample, LaserScan, Message, WheelOdometry
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.perception.scan_layout import SlotLayout

FloatArray = npt.NDArray[np.float64]

GRID_STEP_S = 1e-3


class _HeldSignal:
    """A scalar signal sampled at increasing times, read back with zero-order hold."""

    def __init__(self) -> None:
        self.times: deque[float] = deque()
        self.values: deque[float] = deque()

    def add(self, t: float, value: float) -> None:
        if self.times and t < self.times[-1]:
            return  # out of order: keep the stream monotonic
        self.times.append(t)
        self.values.append(value)

    def prune(self, before: float) -> None:
        # Keep one sample at or before ``before`` so the value in force there is still known.
        while len(self.times) > 1 and self.times[1] <= before:
            self.times.popleft()
            self.values.popleft()

    def __bool__(self) -> bool:
        return bool(self.times)

    def latest_time(self) -> float:
        return self.times[-1]

    def sample(self, grid: FloatArray) -> FloatArray:
        times = np.fromiter(self.times, dtype=np.float64)
        values = np.fromiter(self.values, dtype=np.float64)
        idx = np.searchsorted(times, grid, side="right") - 1
        return values[np.clip(idx, 0, values.size - 1)]


def integrate_planar(
    grid: FloatArray, speed: FloatArray, yaw_rate: FloatArray, t_ref: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pose (x, y, yaw) on ``grid`` relative to the pose at ``t_ref`` (which must lie in the grid).

    ``speed`` / ``yaw_rate`` are held over each grid interval (midpoint heading for x, y).
    """
    dt = np.diff(grid)
    w = yaw_rate[:-1]
    v = speed[:-1]
    yaw = np.concatenate([[0.0], np.cumsum(w * dt)])
    mid = yaw[:-1] + 0.5 * w * dt
    x = np.concatenate([[0.0], np.cumsum(v * dt * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(v * dt * np.sin(mid))])
    yaw0 = float(np.interp(t_ref, grid, yaw))
    x0 = float(np.interp(t_ref, grid, x))
    y0 = float(np.interp(t_ref, grid, y))
    c, s = math.cos(-yaw0), math.sin(-yaw0)
    dx, dy = x - x0, y - y0
    return c * dx - s * dy, s * dx + c * dy, yaw - yaw0


class LidarDeskew(Perception):
    """Per-beam motion correction of LIDAR scans from IMU yaw rate and wheel odometry."""

    name: ClassVar[str] = "lidar-deskew"
    inputs: ClassVar[tuple[type, ...]] = (LaserScan, ImuSample, WheelOdometry, AttitudeEstimate)
    outputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    feeds_slam: ClassVar[bool] = True  # de-skewed scans replace the raw LIDAR scans as SLAM input

    class Config(PluginConfig):
        lidar: str = Field("lidar", description="robot mount name of the LIDAR")
        imu: str = Field("imu", description="robot mount name of the IMU")
        lidar_frame: str = Field("laser", description="frame id of the scans to correct")
        output_frame: str = Field("laser_deskewed", description="frame id of the corrected scans")
        stamp_at: Literal["first_beam", "last_beam"] = Field("first_beam", description="which beam the stamp marks")
        use_imu_yaw_rate: bool = Field(True, description="yaw rate from the gyro (else from odometry)")
        history_s: float = Field(2.0, gt=0, description="how much IMU / odometry history to keep")

    config: Config

    def on_configure(self) -> None:
        robot = self.context.robot
        lidar = robot.mount(self.config.lidar)
        self.lidar_xy = (lidar.x, lidar.y)
        self.lidar_yaw = math.radians(lidar.yaw_deg)
        self.base_from_imu = robot.mount(self.config.imu).transform().attitude.as_matrix()
        self.gyro_bias_base = np.zeros(3)
        self.yaw_rate = _HeldSignal()
        self.odo_speed = _HeldSignal()
        self.odo_rate = _HeldSignal()
        self.counters = {"scans": 0, "corrected": 0, "passthrough": 0, "extrapolated": 0, "ignored": 0}
        self.max_correction_m = 0.0

    def process(self, message: Message) -> Sequence[Message]:
        if isinstance(message, ImuSample):
            gyro = self.base_from_imu @ np.asarray(message.angular_velocity, dtype=np.float64)
            value = float(gyro[2] - self.gyro_bias_base[2])
            if math.isfinite(value):
                self.yaw_rate.add(message.header.stamp, value)
            return []
        if isinstance(message, WheelOdometry):
            self.odo_speed.add(message.header.stamp, float(message.linear))
            self.odo_rate.add(message.header.stamp, float(message.angular))
            return []
        if isinstance(message, AttitudeEstimate):
            self.gyro_bias_base = self.base_from_imu @ np.asarray(message.gyro_bias, dtype=np.float64)
            return []
        if isinstance(message, LaserScan):
            if message.header.frame_id != self.config.lidar_frame:
                self.counters["ignored"] += 1
                return []
            return [self.deskew(message)]
        return []

    # ------------------------------------------------------------------ correction

    def beam_times(self, scan: LaserScan) -> FloatArray | None:
        n = scan.ranges.size
        step = scan.time_increment
        if not step and scan.scan_time > 0 and n:
            step = scan.scan_time / n
        if not step or not math.isfinite(step):
            return None
        index = np.arange(n, dtype=np.float64)
        ref = 0 if self.config.stamp_at == "first_beam" else n - 1
        return scan.header.stamp + (index - ref) * step

    def deskew(self, scan: LaserScan) -> LaserScan:
        """The corrected scan, re-binned into the input's slots (nearest return per slot)."""
        self.counters["scans"] += 1
        corrected = self.corrected_points(scan)
        if corrected is None:
            self.counters["passthrough"] += 1
            return self._reframed(scan, scan.ranges.copy(), scan.intensities.copy())
        x_l, y_l, mask = corrected
        intensities = scan.intensities[mask] if scan.intensities.size == scan.ranges.size else None
        out_ranges, out_int = _rebin_nearest(x_l, y_l, intensities, SlotLayout.of(scan), scan.ranges.size)
        self.counters["corrected"] += 1
        return self._reframed(scan, out_ranges, out_int)

    def corrected_points(self, scan: LaserScan) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]] | None:
        """Valid returns moved to the reference-time LIDAR frame, before re-binning: (x, y, valid mask).

        None when the scan has no beam timing or there is no motion data. Re-binning into 0.5 deg
        slots moves a point sideways by up to ``range * 0.25 deg``; consumers that take points can
        use these exact ones.
        """
        stamp = scan.header.stamp
        rate_signal = self.yaw_rate if (self.config.use_imu_yaw_rate and self.yaw_rate) else self.odo_rate
        times = self.beam_times(scan)
        if times is None or not (rate_signal or self.odo_speed):
            return None
        t0, t1 = float(min(times[0], times[-1], stamp)), float(max(times[0], times[-1], stamp))
        latest = max((s.latest_time() for s in (rate_signal, self.odo_speed) if s), default=t1)
        if latest < t1:
            self.counters["extrapolated"] += 1
        steps = max(2, math.ceil((t1 - t0) / GRID_STEP_S) + 1)
        grid = np.linspace(t0, t1, steps)
        yaw_rate = rate_signal.sample(grid) if rate_signal else np.zeros_like(grid)
        speed = self.odo_speed.sample(grid) if self.odo_speed else np.zeros_like(grid)
        px, py, pyaw = integrate_planar(grid, speed, yaw_rate, stamp)
        for signal in (self.yaw_rate, self.odo_speed, self.odo_rate):
            signal.prune(t0 - self.config.history_s)

        mask = scan.valid_mask
        ranges = scan.ranges[mask].astype(np.float64)
        angles = scan.angles[mask]
        bx, by, byaw = (np.interp(times[mask], grid, a) for a in (px, py, pyaw))
        # LIDAR frame at t_i -> base_link at t_i -> base_link at the reference time -> LIDAR frame.
        lx, ly = self.lidar_xy
        a = angles + self.lidar_yaw
        x_b = lx + ranges * np.cos(a)
        y_b = ly + ranges * np.sin(a)
        c, s = np.cos(byaw), np.sin(byaw)
        x_r = bx + c * x_b - s * y_b - lx
        y_r = by + s * x_b + c * y_b - ly
        cl, sl = math.cos(-self.lidar_yaw), math.sin(-self.lidar_yaw)
        x_l = cl * x_r - sl * y_r
        y_l = sl * x_r + cl * y_r
        if ranges.size:
            moved = np.hypot(x_l - ranges * np.cos(angles), y_l - ranges * np.sin(angles))
            self.max_correction_m = max(self.max_correction_m, float(moved.max()))
        return x_l, y_l, mask

    def _reframed(
        self, scan: LaserScan, ranges: npt.NDArray[np.float32], intensities: npt.NDArray[np.float32]
    ) -> LaserScan:
        return LaserScan(
            Header(scan.header.stamp, self.config.output_frame),
            angle_min=scan.angle_min,
            angle_max=scan.angle_max,
            angle_increment=scan.angle_increment,
            time_increment=0.0,
            scan_time=scan.scan_time,
            range_min=scan.range_min,
            range_max=scan.range_max,
            ranges=ranges,
            intensities=intensities,
        )

    def stats(self) -> dict[str, Any]:
        return {**self.counters, "max_correction_m": self.max_correction_m}


def _rebin_nearest(
    x: FloatArray, y: FloatArray, intensities: npt.NDArray[np.float32] | None, layout: SlotLayout, count: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Nearest point per slot (and its intensity) for a partial or full layout."""
    ranges = np.full(count, np.nan, dtype=np.float32)
    out_int = np.zeros(count if intensities is not None else 0, dtype=np.float32)
    if x.size == 0:
        return ranges, out_int
    r = np.hypot(x, y)
    slots = layout.index(np.arctan2(y, x))
    keep = slots >= 0
    order = np.lexsort((r[keep], slots[keep]))
    kept_slots = slots[keep][order]
    first = np.concatenate([[True], kept_slots[1:] != kept_slots[:-1]])
    chosen = np.nonzero(keep)[0][order][first]
    ranges[slots[chosen]] = r[chosen]
    if intensities is not None:
        out_int[slots[chosen]] = intensities[chosen]
    return ranges, out_int


PLUGINS = [LidarDeskew]
