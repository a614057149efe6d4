"""Wheel (track) odometry from cumulative encoder counts: differential drive, midpoint integration.

``ds = (dR + dL) / 2`` and ``dyaw = (dR - dL) / track_width`` (ros_arduino_bridge ``base_controller.py``),
with counts differenced modulo 2**32 so a wrapping int32 counter on the board is harmless.
"""

from __future__ import annotations

import math

from trenchbot.core.messages import Header, Pose2D, WheelOdometry, wrap_angle


def tick_delta(new: int, old: int) -> int:
    """Signed difference of two int32 counters, correct across wrap-around."""
    d = (new - old) & 0xFFFFFFFF
    return d - (1 << 32) if d >= 1 << 31 else d


class TrackOdometry:
    """Integrates encoder counts into a pose in ``odom``; velocities from the board's own clock."""

    def __init__(self, ticks_per_m: float, track_width: float, *, start: Pose2D | None = None) -> None:
        if ticks_per_m <= 0 or track_width <= 0:
            raise ValueError("ticks_per_m and track_width must be positive")
        self.ticks_per_m = ticks_per_m
        self.track_width = track_width
        self.pose = start or Pose2D()
        self._last: tuple[int, int, int] | None = None  # (board ms, left, right)
        self.linear = 0.0
        self.angular = 0.0

    def reset_counts(self) -> None:
        """Forget the last counts (after RESET_ENCODERS or a reconnection); the pose is kept."""
        self._last = None

    def update(self, board_ms: int, left: int, right: int, stamp: float, frame_id: str = "odom") -> WheelOdometry:
        if self._last is not None:
            last_ms, last_l, last_r = self._last
            dl = tick_delta(left, last_l) / self.ticks_per_m
            dr = tick_delta(right, last_r) / self.ticks_per_m
            dt = ((board_ms - last_ms) & 0xFFFFFFFF) / 1000.0
            ds = (dl + dr) / 2.0
            dyaw = (dr - dl) / self.track_width
            p = self.pose
            mid = p.yaw + dyaw / 2.0
            self.pose = Pose2D(p.x + ds * math.cos(mid), p.y + ds * math.sin(mid), wrap_angle(p.yaw + dyaw))
            if dt > 0:
                self.linear, self.angular = ds / dt, dyaw / dt
        self._last = (board_ms, left, right)
        return WheelOdometry(Header(stamp, frame_id), self.pose, self.linear, self.angular, left, right)
