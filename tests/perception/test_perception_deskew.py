"""LIDAR de-skew: a scanner sweeping while the robot turns / drives, corrected with IMU + odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import (
    Attitude,
    AttitudeEstimate,
    Header,
    ImuSample,
    LaserScan,
    Pose2D,
    WheelOdometry,
)
from trenchbot.core.profile import Mount, RobotSpec
from trenchbot.plugins.perception.deskew import LidarDeskew, integrate_planar

N = 720
INC = 2 * math.pi / N
SCAN_TIME = 0.1


def square_room_scan(v: float, w: float, *, half: float = 2.0, stamp_at: str = "first_beam",
                     lidar_x: float = 0.0, stamp: float = 1.0) -> LaserScan:
    """A LIDAR at (lidar_x, 0) on a robot moving at (v, w) from the origin at t = stamp, in a square room."""
    dt = SCAN_TIME / N
    ranges = np.empty(N, dtype=np.float32)
    ref = 0 if stamp_at == "first_beam" else N - 1
    for i in range(N):
        tau = (i - ref) * dt
        yaw = w * tau
        if abs(w) > 1e-12:
            bx, by = v / w * math.sin(yaw), v / w * (1 - math.cos(yaw))
        else:
            bx, by = v * tau, 0.0
        ox, oy = bx + math.cos(yaw) * lidar_x, by + math.sin(yaw) * lidar_x
        a = yaw - math.pi + i * INC
        dx, dy = math.cos(a), math.sin(a)
        hits = []
        for wall, d, o in ((half, dx, ox), (-half, dx, ox), (half, dy, oy), (-half, dy, oy)):
            if abs(d) > 1e-12:
                t = (wall - o) / d
                if t > 0:
                    hits.append(t)
        ranges[i] = min(hits)
    return LaserScan(Header(stamp, "laser"), -math.pi, -math.pi + (N - 1) * INC, INC, dt, SCAN_TIME, 0.15, 12.0,
                     ranges, intensities=np.arange(N, dtype=np.float32))


def stage(params=None, robot=None) -> LidarDeskew:
    s = LidarDeskew(params or {}, context=RuntimeContext(robot=robot))
    s.setup()
    return s


def feed_motion(s: LidarDeskew, v: float, w: float, t0: float, t1: float, *, odo_w: float | None = None) -> None:
    for k in range(round((t1 - t0) * 200) + 1):
        t = t0 + k / 200
        s.process(ImuSample(Header(t, "imu"), (0.0, 0.0, w), (0.0, 0.0, 9.81)))
    for k in range(round((t1 - t0) * 50) + 1):
        t = t0 + k / 50
        s.process(WheelOdometry(Header(t, "odom"), Pose2D(), v, w if odo_w is None else odo_w))


def square_error(scan: LaserScan | np.ndarray, half: float = 2.0, lidar_x: float = 0.0) -> float:
    """Largest distance of the scan's points from the square room's walls (in the reference pose)."""
    pts = (scan.points() if isinstance(scan, LaserScan) else scan) + np.array([lidar_x, 0.0])
    d = np.minimum(np.abs(np.abs(pts[:, 0]) - half), np.abs(np.abs(pts[:, 1]) - half))
    return float(d.max())


def test_integrate_planar_circle() -> None:
    grid = np.linspace(0.0, 1.0, 1001)
    x, y, yaw = integrate_planar(grid, np.full_like(grid, 0.5), np.full_like(grid, 1.0), 0.0)
    assert yaw[-1] == pytest.approx(1.0)
    assert x[-1] == pytest.approx(0.5 * math.sin(1.0), abs=1e-6)
    assert y[-1] == pytest.approx(0.5 * (1 - math.cos(1.0)), abs=1e-6)
    # Relative to the end: the start lies behind.
    x, y, yaw = integrate_planar(grid, np.full_like(grid, 0.5), np.zeros_like(grid), 1.0)
    assert x[0] == pytest.approx(-0.5) and yaw[0] == 0.0


@pytest.mark.parametrize(("v", "w"), [(0.0, 1.0), (0.4, 0.0), (0.3, -0.8)])
def test_deskew_removes_motion_distortion(v: float, w: float) -> None:
    raw = square_room_scan(v, w)
    assert square_error(raw) > 0.02  # visibly skewed
    s = stage()
    feed_motion(s, v, w, 0.5, 1.2)
    (out,) = s.process(raw)
    assert out.header == Header(1.0, "laser_deskewed")
    assert out.time_increment == 0.0 and out.ranges.size == N
    # Re-binned into 0.5 deg slots: a point may move sideways by range * 0.25 deg (<= 2.9 m * 4.4 mrad).
    assert square_error(out) < 0.015 < square_error(raw)
    assert s.stats()["corrected"] == 1 and s.stats()["max_correction_m"] > 0.02
    x, y, _ = s.corrected_points(raw)
    assert square_error(np.column_stack([x, y])) < 1e-3  # exact before re-binning


def test_last_beam_stamp_and_lidar_mount_offset() -> None:
    robot = RobotSpec(sensors={**RobotSpec().sensors, "lidar": Mount(x=0.12, z=0.16)})
    raw = square_room_scan(0.3, 0.9, stamp_at="last_beam", lidar_x=0.12)
    s = stage({"stamp_at": "last_beam"}, robot=robot)
    feed_motion(s, 0.3, 0.9, 0.5, 1.2)
    (out,) = s.process(raw)
    assert square_error(raw, lidar_x=0.12) > 0.02
    assert square_error(out, lidar_x=0.12) < 0.015
    x, y, _ = s.corrected_points(raw)
    assert square_error(np.column_stack([x, y]), lidar_x=0.12) < 1e-3


def test_imu_yaw_rate_beats_slipping_odometry_and_bias_is_removed() -> None:
    raw = square_room_scan(0.0, 1.0)
    # Tracks slip: odometry claims 0.6 rad/s. The gyro reads 1.0 + bias 0.05, bias known from attitude.
    s = stage()
    s.process(AttitudeEstimate(Header(0.5, "base_link"), Attitude(), 0.0, (0.0, 0.0, 0.05)))
    for k in range(141):
        t = 0.5 + k / 200
        s.process(ImuSample(Header(t, "imu"), (0.0, 0.0, 1.05), (0.0, 0.0, 9.81)))
    for k in range(36):
        s.process(WheelOdometry(Header(0.5 + k / 50, "odom"), Pose2D(), 0.0, 0.6))
    (out,) = s.process(raw)
    assert square_error(out) < 0.015
    odo_only = stage({"use_imu_yaw_rate": False})
    for k in range(36):
        odo_only.process(WheelOdometry(Header(0.5 + k / 50, "odom"), Pose2D(), 0.0, 0.6))
    (worse,) = odo_only.process(raw)
    assert square_error(worse) > 4 * square_error(out)


def test_extrapolates_when_motion_data_ends_before_the_scan_does() -> None:
    raw = square_room_scan(0.0, 1.0)
    s = stage()
    feed_motion(s, 0.0, 1.0, 0.5, 1.0)  # nothing after the first beam
    (out,) = s.process(raw)
    assert s.stats()["extrapolated"] == 1
    assert square_error(out) < 0.015


def test_passthrough_without_motion_data_or_timing_and_other_frames_ignored() -> None:
    raw = square_room_scan(0.0, 1.0)
    s = stage()
    (out,) = s.process(raw)
    assert s.stats()["passthrough"] == 1
    assert np.array_equal(out.ranges, raw.ranges, equal_nan=True) and out.header.frame_id == "laser_deskewed"
    feed_motion(s, 0.0, 1.0, 0.5, 1.2)
    untimed = square_room_scan(0.0, 1.0)
    untimed.time_increment = 0.0
    untimed.scan_time = 0.0
    s.process(untimed)
    assert s.stats()["passthrough"] == 2
    assert s.process(LaserScan(Header(1.0, "base_link_depth"), -math.pi, math.pi, INC, 0, 0, 0, 10, np.ones(N))) == []
    assert s.stats()["ignored"] == 1


def test_scan_time_used_when_time_increment_missing() -> None:
    raw = square_room_scan(0.0, 1.0)
    raw.time_increment = 0.0
    s = stage()
    feed_motion(s, 0.0, 1.0, 0.5, 1.2)
    (out,) = s.process(raw)
    assert square_error(out) < 0.015
