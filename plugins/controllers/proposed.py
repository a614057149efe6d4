"""The paper's fusion (section 3.4, Figure 11): track the global path; detour with DWA only around new obstacles.

- **track**: the tracker (``pid-tracker`` by default) follows the global path at constant speed
  while the path ahead is free;
- when a *new* obstacle (not in the static map) comes within ``path_clearance`` of the path in the
  next ``obstacle_lookahead`` metres, every path point within one robot length of the obstacle is
  deleted; the first remaining point beyond them is the local goal;
- **avoid**: DWA (the cheapest admissible rollout each cycle) drives from the robot to that local
  goal, referenced to the straight segment between them (``local_reference``: to a path planned
  around the obstacle instead);
- on reaching the local goal (within ``local_goal_tolerance``, or once the robot's progress along
  the global path passes it) the tracker **resumes** the global path from there; it resumes from
  where the robot is as soon as no new obstacle lies on the path ahead any more
  (``resume_when_clear``: the paper follows the global path "while it is feasible"; a box that crossed
  the trench and moved on leaves the path free before the detour's end).

A local goal that the obstacle has moved onto, or an obstacle that grew past it, starts a new
detour from where the robot is (counted as another local planner call). Within one detour the
reference is replanned every ``detour_refresh_s`` while an obstacle lies on it or none was found
(a box that was crossing the trench when the detour began has moved on): same local goal, same
local planner call, counted as ``detour_replans``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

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
        resume_when_clear: bool = Field(
            True, description="resume the global path as soon as no new obstacle lies on it ahead (a box that "
            "crossed the trench and moved on), instead of driving the detour to its local goal"
        )
        rejoin_distance: float = Field(
            1.5, ge=0, description="on resuming, drive straight to the global path this far ahead of the robot's "
            "projection on it (shorter where the straight line would pass nearer an obstacle than the guard "
            "allows) instead of steering back onto it at once; 0: at once, m"
        )
        local_reference: bool = Field(
            False, description="reference DWA to a path planned around the obstacle on the obstacle layer; false "
            "(the default, the paper's wording): the straight segment to the local goal, DWA keeping its own margin"
        )
        clearance_horizon_s: float = Field(
            0.0, ge=0, description="while tracking: a tracker command that would bring the body nearer than "
            "clearance_m to an obstacle within this time hands the cycle to DWA on the same path (its rollouts keep "
            "clearance_m where there is room); 0: off, s",
        )

    config: Config

    def _reset_mission(self) -> None:
        super()._reset_mission()
        self._reference_planned = False  # the detour's reference was planned, not the straight fallback
        self._next_refresh = -math.inf
        self._ignore_static = False  # the detour began for an obstacle the static map explains
        self.track_path: Path | None = None  # what the tracker follows: the global path or the way back to it
        self.clearance_cycles = 0  # tracking cycles DWA drove to keep clearance_m
        self._clearance_dwa = False

    def on_new_path(self, path: Path, t: float) -> None:
        self.mode = "track"
        self.local_path = None
        self._follow(path)

    def _follow(self, path: Path, start_s: float | None = None) -> None:
        """Hand ``path`` to the tracker, braking for the goal circle (a tracker without ``follow`` is reset)."""
        self.track_path = path
        follow = getattr(self.tracker_ctl, "follow", None)
        if callable(follow):
            follow(path, start_s=start_s, stop_short=self.config.goal_tolerance)
        else:
            self.tracker_ctl.reset()

    def _start_detour(self, inputs: ControlInput, blockage: Blockage, *, ignore_static: bool = False) -> None:
        self.begin_episode(blockage)
        self._ignore_static = ignore_static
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

    def _resume(self, s_resume: float, inputs: ControlInput) -> None:
        self.mode = "track"
        self.local_path = None
        assert self.global_path is not None
        join = self._rejoin(inputs, s_resume)
        if join is None:
            self._follow(self.global_path, s_resume)
            return
        path, s_join = join
        self.episode_until_s = s_join  # back on the global path there: the detour episode ends
        self._follow(path, 0.0)

    def _rejoin(self, inputs: ControlInput, s_resume: float) -> tuple[Path, float] | None:
        """The way back onto the global path: a straight line from the robot to the path point
        ``rejoin_distance`` ahead, then the rest of the path, and that point's arc length; None to
        steer back at once. Steering back at once from a few centimetres off the path at the
        tracker's 0.4 m look-ahead is a sharp S-bend, ~h^2/0.4 m longer than the straight line; a
        line to a point at distance L ahead adds only ~h^2 / 2L. The line keeps the guard's margin, or
        ``clearance_m`` where that is more, from every obstacle point (a line to a point beyond an obstacle
        cuts the corner of the global path planned round it); where it does not, the point is brought
        nearer (down to 0.5 m)."""
        distance = self.config.rejoin_distance
        cursor = self.global_cursor
        if distance <= 0 or cursor is None or self.global_path is None:
            return None
        pose = inputs.pose
        s0 = max(s_resume, cursor.project(pose.x, pose.y, update=False).s)
        obstacles = inputs.obstacles
        tree = cKDTree(obstacles) if obstacles is not None and len(obstacles) else None
        keep = self.robot.width / 2 + max(self.config.stop_margin, self.config.clearance_m)
        while distance >= 0.5:
            s_join = min(s0 + distance, cursor.length)
            end = np.array(cursor.point_at(s_join))
            line = densify(np.vstack(([pose.x, pose.y], end)), 0.05)
            if tree is None or not np.isfinite(tree.query(line, distance_upper_bound=keep)[0]).any():
                rest = cursor.points[cursor.s > s_join + 1e-6]
                points = np.vstack((line, rest)) if len(rest) else line
                return Path(Header(inputs.stamp, "map"), points), s_join
            distance /= 2
        return None

    def navigate(self, inputs: ControlInput, s: float) -> VelocityCommand:
        if self.mode == "avoid":
            assert self.blockage is not None and self.local_path is not None
            goal = self.blockage.local_goal
            reached = math.hypot(goal[0] - inputs.pose.x, goal[1] - inputs.pose.y) < self.config.local_goal_tolerance
            if reached or s >= self.blockage.s_to:
                self.episode_until_s = None
                self._resume(max(s, self.blockage.s_to) if reached else s, inputs)
            else:
                again = self.find_blockage(s, ignore_static=self._ignore_static)
                if again is None and self.config.resume_when_clear:
                    self.episode_until_s = None
                    self._resume(s, inputs)  # the path ahead is free again: back on it from here
                    self.detours_cut_short += 1
                    return self._track(inputs)
                if again is not None and again.s_to > self.blockage.s_to + 0.2:
                    self._start_detour(inputs, again, ignore_static=self._ignore_static)  # moved on or grew
                else:
                    self._refresh_detour(inputs)
                assert self.local_path is not None
                return self.run_local_planner(inputs, self.local_path)
        ignore_static = False
        blockage = self.find_blockage(s)
        if blockage is None and self.guard_blocked(inputs.stamp):
            ignore_static = True  # something the static map explains is in the way
            blockage = self.find_blockage(s, ignore_static=True)
        if blockage is not None:
            self._start_detour(inputs, blockage, ignore_static=ignore_static)
            assert self.local_path is not None
            return self.run_local_planner(inputs, self.local_path)
        self.mode = "track"
        return self._track(inputs)

    def _track(self, inputs: ControlInput) -> VelocityCommand:
        """The tracker on the path it follows now: the global path, or the way back onto it. Where the
        tracker's command would pass an obstacle nearer than ``clearance_m`` (the tracker cuts the corners
        of a path planned round it, by up to 7 cm), DWA drives this cycle on the same path."""
        if self.track_path is not inputs.path and self.track_path is not None:
            inputs = ControlInput(inputs.stamp, inputs.pose, inputs.velocity, self.track_path, inputs.scan,
                                  inputs.obstacles)
        command = self.tracker_ctl.compute(inputs)
        c = self.config
        obstacles = inputs.obstacles
        if c.clearance_m <= 0 or c.clearance_horizon_s <= 0 or obstacles is None or len(obstacles) == 0:
            return command
        if not self.guard.comes_within(inputs.pose, self.limits.clamp(command), obstacles, c.clearance_m,
                                       c.clearance_horizon_s):
            self._clearance_dwa = False
            return command
        if not self._clearance_dwa:
            self.local.reset()
            self._clearance_dwa = True
        self.clearance_cycles += 1
        assert inputs.path is not None
        return self.run_local_planner(inputs, inputs.path)


    def stats(self) -> dict[str, Any]:
        return {**super().stats(), "clearance_cycles": self.clearance_cycles}


PLUGINS = [ProposedFusion]
