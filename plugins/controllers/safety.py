"""Safety stops, applied to every command a fusion policy sends.

- **Imminent collision**: the commanded (v, w) is held for the time the base needs to stop plus
  a reaction time; if the swept volume (the body rectangle at each pose along the way, its face
  in the direction of travel moved out by ``front_margin`` for the points the caller counts as
  new obstacles, all of them by default) would come nearer than ``margin`` to an obstacle point *and nearer than it is now*, the command is replaced by a stop. Motions that
  take the body away from an obstacle it is already close to stay allowed, so the guard never
  freezes the robot against a wall. The obstacle points are whatever the caller knows: the
  navigation policies hand it their obstacle layer (the LIDAR's returns and the depth camera's
  held ones, which stay while the camera is too near to see them), so a cable hanging across
  the channel above the LIDAR plane stops the robot ``front_margin`` before it.
- **Pose lost**: while SLAM reports itself degraded for longer than ``degraded_timeout_s`` the
  robot stops, and moves again once the pose is back.

The chassis watchdog (tracks stop when no command arrives in time) lives in the chassis device.
"""

from __future__ import annotations

import math

import numpy as np
from trenchbot.core.messages import FloatArray, Pose2D, VelocityCommand
from trenchbot.plugins.controllers.geometry import to_body
from trenchbot.plugins.controllers.limits import MotionLimits


def rectangle_distance(points: FloatArray, half_length: float, half_width: float) -> FloatArray:
    """Signed distance of body-frame points to the body rectangle (negative inside). Broadcasts."""
    dx = np.abs(points[..., 0]) - half_length
    dy = np.abs(points[..., 1]) - half_width
    outside = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    inside = np.minimum(np.maximum(dx, dy), 0.0)
    return outside + inside


class SafetyGuard:
    def __init__(
        self,
        *,
        length: float,
        width: float,
        limits: MotionLimits,
        margin: float = 0.05,
        reaction_time: float = 0.3,
        degraded_timeout_s: float = 2.0,
        steps: int = 8,
        front_margin: float = 0.0,
    ) -> None:
        self.half_length = length / 2
        self.half_width = width / 2
        self.front_margin = front_margin
        self.limits = limits
        self.margin = margin
        self.reaction_time = reaction_time
        self.degraded_timeout_s = degraded_timeout_s
        self.steps = steps
        self._degraded_since: float | None = None
        self.collision_stops = 0
        self.pose_lost_stops = 0
        self._stopping_for: str | None = None
        self.min_clearance = math.inf

    def clearance(self, pose: Pose2D, obstacles: FloatArray) -> float:
        """Distance from the body rectangle at ``pose`` to the nearest obstacle point (inf if none)."""
        if len(obstacles) == 0:
            return math.inf
        return float(rectangle_distance(to_body(obstacles, pose), self.half_length, self.half_width).min())

    def pose_lost(self, degraded: bool, stamp: float) -> bool:
        if not degraded:
            self._degraded_since = None
            return False
        if self._degraded_since is None:
            self._degraded_since = stamp
        return stamp - self._degraded_since > self.degraded_timeout_s

    def imminent_collision(
        self, pose: Pose2D, command: VelocityCommand, obstacles: FloatArray, *, ahead: FloatArray | None = None
    ) -> bool:
        """Would holding ``command`` for the stopping time bring the swept body nearer than ``margin`` to an
        obstacle point (and nearer than it is now)? ``ahead``: the points that count with ``front_margin``
        (every point of ``obstacles`` when None; pass the new obstacles to keep the mapped walls, which
        the path keeps the planner's margin from, at ``margin`` only)."""
        if command.linear == 0.0 and command.angular == 0.0:
            return False
        v, w = command.linear, command.angular
        t_stop = max(abs(v) / self.limits.linear_accel, abs(w) / self.limits.angular_accel) + self.reaction_time
        if ahead is None:
            return self._closing(pose, v, w, t_stop, obstacles, self.front_margin)
        return self._closing(pose, v, w, t_stop, obstacles, 0.0) or self._closing(
            pose, v, w, t_stop, ahead, self.front_margin
        )

    def comes_within(
        self, pose: Pose2D, command: VelocityCommand, obstacles: FloatArray, distance: float, horizon: float
    ) -> bool:
        """Would holding ``command`` for ``horizon`` seconds bring the body nearer than ``distance`` to an
        obstacle point, and nearer than it is now (the clearance test of path tracking)?"""
        if command.linear == 0.0 and command.angular == 0.0:
            return False
        return self._closing(pose, command.linear, command.angular, horizon, obstacles, 0.0, margin=distance)

    def _closing(
        self, pose: Pose2D, v: float, w: float, t_stop: float, obstacles: FloatArray, front: float,
        *, margin: float | None = None,
    ) -> bool:
        margin = self.margin if margin is None else margin
        if len(obstacles) == 0:
            return False
        # the swept rectangle: the face in the direction of travel moved out by ``front``
        ext = front if abs(v) > 1e-9 else 0.0
        shift = math.copysign(ext / 2, v)
        half_length = self.half_length + ext / 2
        radius = math.hypot(half_length + abs(shift), self.half_width)
        reach = abs(v) * t_stop + abs(w) * t_stop * radius
        body = to_body(obstacles, pose)
        near = np.hypot(body[:, 0], body[:, 1]) <= radius + reach + margin
        body = body[near]
        if len(body) == 0:
            return False
        offset = np.array([shift, 0.0])
        now = rectangle_distance(body - offset, half_length, self.half_width)
        t = np.linspace(t_stop / self.steps, t_stop, self.steps)
        theta = w * t
        straight = abs(w) < 1e-6
        xs = v * t if straight else v / w * np.sin(theta)
        ys = np.zeros_like(t) if straight else v / w * (1.0 - np.cos(theta))
        c, s = np.cos(theta), np.sin(theta)
        dx = body[None, :, 0] - xs[:, None]
        dy = body[None, :, 1] - ys[:, None]
        local = np.stack((c[:, None] * dx + s[:, None] * dy, -s[:, None] * dx + c[:, None] * dy), axis=-1)
        future = rectangle_distance(local - offset, half_length, self.half_width)
        closing = (future < margin) & (future < now[None, :] - 1e-3)
        return bool(closing.any())

    def filter(
        self, stamp: float, pose: Pose2D, command: VelocityCommand, obstacles: FloatArray, *, degraded: bool = False,
        ahead: FloatArray | None = None,
    ) -> tuple[VelocityCommand, str | None]:
        """The command to send and, when it was replaced by a stop, why (``ahead``: see imminent_collision)."""
        self.min_clearance = min(self.min_clearance, self.clearance(pose, obstacles))
        reason: str | None = None
        if self.pose_lost(degraded, stamp):
            reason = "pose lost"
        elif self.imminent_collision(pose, command, obstacles, ahead=ahead):
            reason = "imminent collision"
        if reason is not None and reason != self._stopping_for:
            if reason == "pose lost":
                self.pose_lost_stops += 1
            else:
                self.collision_stops += 1
        self._stopping_for = reason
        if reason is not None:
            return VelocityCommand(stamp, 0.0, 0.0), reason
        return command, None
