"""The crawler's motion limits as the controllers use them, derived from the profile's RobotSpec."""

from __future__ import annotations

import math
from dataclasses import dataclass

from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import VelocityCommand
from trenchbot.core.profile import RobotSpec


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Velocity and acceleration bounds of a tracked differential-drive base.

    ``max_track_speed`` bounds each track's surface speed: a turn at speed takes it from the faster
    track, so the body's (v, w) set is a diamond clipped by the linear and angular limits.
    """

    max_linear: float
    max_angular: float
    linear_accel: float
    angular_accel: float
    track_width: float
    max_track_speed: float
    min_linear: float = 0.0

    @classmethod
    def from_robot(
        cls,
        robot: RobotSpec,
        *,
        max_linear: float | None = None,
        max_angular: float | None = None,
        min_linear: float = 0.0,
    ) -> MotionLimits:
        v = robot.cruise_speed if max_linear is None else max_linear
        w = robot.max_angular_speed if max_angular is None else max_angular
        if v <= 0 or w <= 0:
            raise ConfigError(f"speed limits must be positive (linear {v}, angular {w})")
        if min_linear > v:
            raise ConfigError(f"min_linear {min_linear} exceeds max_linear {v}")
        return cls(
            max_linear=min(v, robot.max_linear_speed),
            max_angular=min(w, robot.max_angular_speed),
            linear_accel=robot.max_linear_accel,
            angular_accel=robot.max_angular_accel,
            track_width=robot.track_width,
            max_track_speed=robot.max_linear_speed,
            min_linear=min_linear,
        )

    def clamp(self, command: VelocityCommand) -> VelocityCommand:
        """Clip to the linear/angular limits, then scale both down (keeping the curvature) if a track
        would exceed its speed limit."""
        v = min(max(command.linear, self.min_linear), self.max_linear)
        w = min(max(command.angular, -self.max_angular), self.max_angular)
        fastest = abs(v) + abs(w) * self.track_width / 2
        if fastest > self.max_track_speed > 0:
            scale = self.max_track_speed / fastest
            v, w = v * scale, w * scale
        if not (math.isfinite(v) and math.isfinite(w)):
            v, w = 0.0, 0.0
        return VelocityCommand(command.stamp, v, w)

    def ramp(self, command: VelocityCommand, previous: VelocityCommand, dt: float) -> VelocityCommand:
        """Limit the change from ``previous`` to what the accelerations allow in ``dt``."""
        dv = self.linear_accel * dt
        dw = self.angular_accel * dt
        v = min(max(command.linear, previous.linear - dv), previous.linear + dv)
        w = min(max(command.angular, previous.angular - dw), previous.angular + dw)
        return VelocityCommand(command.stamp, v, w)
