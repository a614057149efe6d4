"""The paper's fusion (section 3.4, Figure 11): track the global path; detour with DWA only around new obstacles.

- **track**: the tracker (``pid-tracker`` by default) follows the global path at constant speed
  while the path ahead is free;
- when a *new* obstacle (not in the static map) comes within ``path_clearance`` of the path in the
  next ``obstacle_lookahead`` metres, every path point within one robot length of the obstacle is
  deleted; the first remaining point beyond them is the local goal;
- **avoid**: DWA (the cheapest admissible rollout each cycle) drives from the robot to that local
  goal, referenced to the straight segment between them;
- on reaching the local goal (within ``local_goal_tolerance``, or once the robot's progress along
  the global path passes it) the tracker **resumes** the global path from there.

A local goal that the obstacle has moved onto, or an obstacle that grew past it, starts a new
detour from where the robot is (counted as another local planner call). Within one detour the
reference is replanned every ``detour_refresh_s`` while an obstacle lies on it or none was found
(a box that was crossing the trench when the detour began has moved on): same local goal, same
local planner call, counted as ``detour_replans``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Header, Path, VelocityCommand
from trenchbot.plugins.controllers.geometry import densify
from trenchbot.plugins.controllers.navigation import Blockage, NavigationConfig, NavigationPolicy


class ProposedFusion(NavigationPolicy):
    """The paper's fusion: track the global path at constant speed, DWA only past new obstacles on it."""

    name: ClassVar[str] = "proposed"

    class Config(NavigationConfig):
        local_goal_tolerance: float = Field(0.2, gt=0, description="m")
        local_reference: bool = Field(
            True, description="reference DWA to a path planned around the obstacle on the obstacle layer "
            "(false: the straight segment to the local goal)"
        )

    config: Config

    def _reset_mission(self) -> None:
        super()._reset_mission()
        self._reference_planned = False  # the detour's reference was planned, not the straight fallback
        self._next_refresh = -math.inf

    def on_new_path(self, path: Path, t: float) -> None:
        self.mode = "track"
        self.local_path = None
        follow = getattr(self.tracker_ctl, "follow", None)
        if callable(follow):
            follow(path)
        else:
            self.tracker_ctl.reset()

    def _start_detour(self, inputs: ControlInput, blockage: Blockage) -> None:
        self.begin_episode(blockage)
        self.local_planner_calls += 1
        self.mode = "avoid"
        start = np.array([inputs.pose.x, inputs.pose.y])
        goal = np.array(blockage.local_goal)
        reference = self.local_reference(inputs.pose, blockage.local_goal) if self.config.local_reference else None
        self._reference_planned = reference is not None
        self._next_refresh = inputs.stamp + self.config.detour_refresh_s
        if reference is None:
            reference = np.vstack((start, goal))
        self.local_path = Path(Header(inputs.stamp, "map"), densify(reference, 0.05))
        self.local.reset()

    def _reference_blocked(self, inputs: ControlInput) -> bool:
        """An obstacle point within half the robot's width of the reference ahead of the robot."""
        assert self.local_path is not None
        obstacles = inputs.obstacles
        if obstacles is None or len(obstacles) == 0:
            return False
        pts = self.local_path.points
        nearest = int(np.argmin(np.hypot(pts[:, 0] - inputs.pose.x, pts[:, 1] - inputs.pose.y)))
        ahead = pts[nearest:]
        dist, _ = cKDTree(obstacles).query(ahead, distance_upper_bound=self.robot.width / 2)
        return bool(np.isfinite(dist).any())

    def _refresh_detour(self, inputs: ControlInput) -> None:
        """Replan the detour's reference (same local goal) when an obstacle moved onto it or none was found."""
        c = self.config
        if not c.local_reference or inputs.stamp < self._next_refresh or self.blockage is None:
            return
        self._next_refresh = inputs.stamp + c.detour_refresh_s
        if self._reference_planned and not self._reference_blocked(inputs):
            return
        reference = self.local_reference(inputs.pose, self.blockage.local_goal)
        if reference is None:
            return
        self._reference_planned = True
        self.detour_replans += 1
        self.local_path = Path(Header(inputs.stamp, "map"), densify(reference, 0.05))
        self.local.reset()

    def _resume(self, s_resume: float) -> None:
        self.mode = "track"
        self.local_path = None
        assert self.global_path is not None
        follow = getattr(self.tracker_ctl, "follow", None)
        if callable(follow):
            follow(self.global_path, start_s=s_resume)
        else:
            self.tracker_ctl.reset()

    def navigate(self, inputs: ControlInput, s: float) -> VelocityCommand:
        if self.mode == "avoid":
            assert self.blockage is not None and self.local_path is not None
            goal = self.blockage.local_goal
            reached = math.hypot(goal[0] - inputs.pose.x, goal[1] - inputs.pose.y) < self.config.local_goal_tolerance
            if reached or s >= self.blockage.s_to:
                self._resume(max(s, self.blockage.s_to) if reached else s)
                self.episode_until_s = None
            else:
                again = self.find_blockage(s)
                if again is not None and again.s_to > self.blockage.s_to + 0.2:
                    self._start_detour(inputs, again)  # the obstacle moved on or grew: a new local goal
                else:
                    self._refresh_detour(inputs)
                assert self.local_path is not None
                return self.run_local_planner(inputs, self.local_path)
        blockage = self.find_blockage(s)
        if blockage is None and self.guard_blocked(inputs.stamp):
            blockage = self.find_blockage(s, ignore_static=True)  # something the static map explains is in the way
        if blockage is not None:
            self._start_detour(inputs, blockage)
            assert self.local_path is not None
            return self.run_local_planner(inputs, self.local_path)
        self.mode = "track"
        return self.tracker_ctl.compute(inputs)


PLUGINS = [ProposedFusion]
