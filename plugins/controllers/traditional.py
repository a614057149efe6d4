"""The traditional fusion (the paper's ref. 27): DWA from turning point to turning point of the global path.

The global path is reduced to its turning points ("delete the redundant points"); each pair of
consecutive turning points is the start and the end of one DWA segment, and when the robot reaches
an end point (within ``waypoint_tolerance``) it becomes the next start. DWA drives the whole way and
avoids obstacles by itself; when it finds no admissible trajectory the robot stops and DWA is
called again on the next cycle (each new call counted). New obstacles on the path are still
detected, only to mark the detour episodes that the tracking error leaves out.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Header, Path, VelocityCommand
from trenchbot.plugins.controllers.geometry import densify, turning_points
from trenchbot.plugins.controllers.navigation import NavigationConfig, NavigationPolicy


class TraditionalFusion(NavigationPolicy):
    """Traditional fusion (ref. 27): every turning point of the global path starts and ends a DWA segment."""

    name: ClassVar[str] = "traditional"

    class Config(NavigationConfig):
        waypoint_tolerance: float = Field(0.2, gt=0, description="a turning point counts as reached this close, m")
        turn_angle_deg: float = Field(2.0, gt=0, description="heading change that makes a vertex a turning point")

    config: Config

    def on_new_path(self, path: Path, t: float) -> None:
        self.waypoints = turning_points(path.points, math.radians(self.config.turn_angle_deg))
        self.segment = 0
        self._failed_last = False
        self._open_segment(t)

    def _open_segment(self, t: float) -> None:
        a, b = self.waypoints[self.segment], self.waypoints[self.segment + 1]
        self.local_path = Path(Header(t, "map"), densify(np.vstack((a, b)), 0.05))
        self.local.reset()
        self.local_planner_calls += 1
        self.mode = f"dwa segment {self.segment + 1}/{len(self.waypoints) - 1}"

    def navigate(self, inputs: ControlInput, s: float) -> VelocityCommand:
        if self.episode_until_s is None:
            blockage = self.find_blockage(s)
            if blockage is not None:
                self.begin_episode(blockage)
        last = len(self.waypoints) - 2
        while self.segment < last:
            end = self.waypoints[self.segment + 1]
            if math.hypot(end[0] - inputs.pose.x, end[1] - inputs.pose.y) >= self.config.waypoint_tolerance:
                break
            self.segment += 1  # the end point becomes the next start
            self._open_segment(inputs.stamp)
        assert self.local_path is not None
        failures = self.local_planner_failures
        command = self.run_local_planner(inputs, self.local_path)
        failed = self.local_planner_failures > failures
        if self._failed_last and not failed:
            self.local_planner_calls += 1  # DWA called again after it gave up
        self._failed_last = failed
        return command


PLUGINS = [TraditionalFusion]
