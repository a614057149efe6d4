"""What every path tracker shares: progress along the path, the speed profile, the stop at its end."""

from __future__ import annotations

import abc
import math
from typing import ClassVar

from pydantic import Field
from trenchbot.core.errors import ControllerError
from trenchbot.core.kinds import ControlInput, Controller
from trenchbot.core.messages import Path, Pose2D, VelocityCommand, wrap_angle
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.controllers.geometry import PathCursor, Projection, densify
from trenchbot.plugins.controllers.limits import MotionLimits


class TrackerConfig(PluginConfig):
    speed: float | None = Field(None, gt=0, description="cruise speed, m/s; default the robot's cruise speed")
    max_angular: float | None = Field(None, gt=0, description="rad/s; default the robot's max angular speed")
    goal_tolerance: float = Field(0.05, gt=0, description="stop this close to the path's end, m")
    min_speed: float = Field(0.03, ge=0, description="creep speed near the end of the path, m/s")
    rotate_threshold_deg: float = Field(
        30.0, gt=0, le=180, description="turn on the spot while the heading error exceeds this (deg). In a 1.2 m "
        "trench a crawler that drives on while still 60 deg off the path swings 0.2 m sideways: at the bench's "
        "turn-around that put it on a bracket"
    )
    spacing: float = Field(0.05, gt=0, description="the path is resampled to this spacing, m")


class PathTracker(Controller, abc.ABC):
    """Base of the trackers: a constant cruise speed, slowing to stop at the path's last point."""

    Config: ClassVar[type[PluginConfig]] = TrackerConfig
    config: TrackerConfig

    def on_configure(self) -> None:
        c = self.config
        self.limits = MotionLimits.from_robot(self.context.robot, max_linear=c.speed, max_angular=c.max_angular)
        self.cursor: PathCursor | None = None
        self._path_key: int | None = None
        self.last_projection: Projection | None = None
        self.finished = False
        self.stop_short = 0.0

    def reset(self) -> None:
        self.cursor = None
        self._path_key = None
        self.last_projection = None
        self.finished = False
        self.reset_state()

    def reset_state(self) -> None:
        """Subclasses forget their own state (integrators)."""

    def follow(self, path: Path, start_s: float | None = None, *, stop_short: float = 0.0) -> PathCursor:
        """Start tracking ``path`` (from arc length ``start_s``, default: where the robot projects).

        ``stop_short``: brake as if the path ended this much earlier (a mission that ends within its goal
        tolerance arrives there slowly instead of crossing into it at cruise speed), creeping on at
        ``min_speed`` to the end."""
        self.reset()
        self.stop_short = max(0.0, stop_short)
        self.cursor = PathCursor(densify(path.points, self.config.spacing))
        self._path_key = id(path)
        if start_s is not None:
            self.cursor.reset(start_s)
        return self.cursor

    def _cursor(self, inputs: ControlInput) -> PathCursor:
        if inputs.path is None or len(inputs.path) == 0:
            raise ControllerError(f"{self.instance_id}: a tracker needs a path")
        if self.cursor is None or id(inputs.path) != self._path_key:
            self.follow(inputs.path)
            assert self.cursor is not None
            self.cursor.project(inputs.pose.x, inputs.pose.y, global_search=True)
        return self.cursor

    def cruise_speed(self, remaining: float) -> float:
        """Constant speed, then a constant deceleration so as to stop at the end of the path."""
        brake = math.sqrt(max(0.0, 2.0 * 0.5 * self.limits.linear_accel * remaining))
        return max(min(self.limits.max_linear, brake), min(self.config.min_speed, self.limits.max_linear))

    def compute(self, inputs: ControlInput) -> VelocityCommand:
        cursor = self._cursor(inputs)
        pose = inputs.pose
        proj = cursor.project(pose.x, pose.y)
        self.last_projection = proj
        end = cursor.points[-1]
        remaining = max(cursor.length - proj.s, 0.0)
        if remaining < self.config.goal_tolerance or (
            remaining < 0.3 and math.hypot(end[0] - pose.x, end[1] - pose.y) < self.config.goal_tolerance
        ):
            self.finished = True
            self.reset_state()
            return VelocityCommand(inputs.stamp, 0.0, 0.0)
        speed = self.cruise_speed(max(remaining - self.stop_short, 0.0))
        v, w = self.steer(inputs, cursor, proj, speed)
        return self.limits.clamp(VelocityCommand(inputs.stamp, v, w))

    @abc.abstractmethod
    def steer(self, inputs: ControlInput, cursor: PathCursor, proj: Projection, speed: float) -> tuple[float, float]:
        """(v, w) for this cycle, given the projection on the path and the speed the profile allows."""

    @staticmethod
    def bearing_to(pose: Pose2D, point: tuple[float, float]) -> float:
        """Angle of ``point`` in the robot frame (rad, left positive)."""
        return wrap_angle(math.atan2(point[1] - pose.y, point[0] - pose.x) - pose.yaw)
