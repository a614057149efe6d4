"""The navigation monitor: ground-truth figures of a simulated mission, for evaluation only.

An observer, not an algorithm: it reads the simulator's ground truth (the ``ground_truth`` poses
the trench simulator publishes, and its scene for clearances) so that a bench result means what
it would mean on the robot. Nothing it computes flows back into the navigation.

Per control cycle (each command the runtime sends) it takes the latest ground-truth pose and:

- adds the distance driven (``path_length_m``);
- when the fusion policy is tracking (not detouring around an obstacle), the distance from the
  robot to the policy's global path prolonged past its ends (``tracking_error_m`` mean,
  ``tracking_error_max_m``): the lateral error;
- when the mission ends, the robot's true distance to the goal (``goal_error_m``): the
  localisation error along the trench shows here;
- the clearance of the body rectangle to the trench walls and to every static and moving
  obstacle that blocks the robot (``min_clearance_m``).

``collisions`` is the simulator's count. Without a simulator (the robot, a replay) it reports
nothing but the pose-based distance.

``mission-end`` is a finite pseudo-device that finishes once the fusion policy's mission is over
(any policy with a ``finished`` attribute), so that a run with ``mission.stop_when_finished`` ends
then instead of at ``mission.duration_s``. The navigation policies (``proposed``, ``traditional``)
no longer need it: with ``end_run: true`` they end the run themselves through
``context.request_stop`` (``bench-nav`` does that); it stays for other policies and older profiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.kinds import Device, FusionPolicy, Observer
from trenchbot.core.messages import Message, Pose2D, PoseStamped, VelocityCommand
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.controllers.dwa import footprint_perimeter
from trenchbot.plugins.controllers.geometry import PathCursor, to_body
from trenchbot.plugins.controllers.safety import rectangle_distance


class NavigationMonitor(Observer):
    """Ground-truth mission figures on the bench: distance, tracking error, clearance, collisions."""

    name: ClassVar[str] = "nav-monitor"

    class Config(PluginConfig):
        sim: str = Field("sim", description="instance id of the trench simulator (ground truth)")
        fusion: str = Field("fusion", description="instance id of the fusion policy")
        truth_frame: str = Field("ground_truth", description="frame id of the simulator's ground-truth poses")
        clearance_every: int = Field(1, ge=1, description="compute the clearance every n-th control cycle")

    config: Config

    def on_configure(self) -> None:
        robot = self.context.robot
        self.outline = footprint_perimeter(robot.length, robot.width, 0.025)
        self.half = (robot.length / 2, robot.width / 2)
        self.truth: Pose2D | None = None
        self.first: Pose2D | None = None
        self.last: Pose2D | None = None
        self.travelled = 0.0
        self.errors: list[float] = []
        self.min_clearance = math.inf
        self.cycles = 0
        self._sim: Any = None
        self._fusion: Any = None
        self.goal_error: float | None = None
        self._path_key: int | None = None
        self._extended: PathCursor | None = None

    def _cross_track(self, path: Any, pose: Pose2D) -> float:
        """Distance from the robot to the path, the path prolonged 10 m past both ends: lateral error only
        (being behind or past the goal along the trench is a localisation error, reported as goal_error_m)."""
        if self._path_key != id(path) or self._extended is None:
            pts = np.asarray(path.points, dtype=np.float64)
            if len(pts) >= 2:
                head = pts[0] - pts[1]
                tail = pts[-1] - pts[-2]
                head = head / max(float(np.linalg.norm(head)), 1e-9)
                tail = tail / max(float(np.linalg.norm(tail)), 1e-9)
                pts = np.vstack((pts[0] + 10.0 * head, pts, pts[-1] + 10.0 * tail))
            self._extended = PathCursor(pts) if len(pts) >= 2 else None
            self._path_key = id(path)
        if self._extended is None:
            return 0.0
        return float(self._extended.distance_to(np.array([[pose.x, pose.y]]))[0])

    def on_activate(self) -> None:
        sim_device = self.context.instances.get(self.config.sim)
        self._sim = getattr(sim_device, "sim", None)
        fusion = self.context.instances.get(self.config.fusion)
        self._fusion = fusion if isinstance(fusion, FusionPolicy) else None

    def on_message(self, source: str, message: Message) -> None:
        if isinstance(message, PoseStamped) and message.header.frame_id == self.config.truth_frame:
            self.truth = message.pose
        elif isinstance(message, VelocityCommand) and source == "runtime":
            self._cycle()

    def _cycle(self) -> None:
        pose = self.truth
        if pose is None:
            return
        self.cycles += 1
        if self.last is not None:
            self.travelled += pose.distance_to(self.last)
        else:
            self.first = pose
        self.last = pose
        fusion = self._fusion
        path = getattr(fusion, "global_path", None)
        finished = bool(getattr(fusion, "finished", False))
        if path is not None and getattr(fusion, "tracking_now", False) and not finished:
            self.errors.append(self._cross_track(path, pose))
        if finished and self.goal_error is None:
            goal = getattr(fusion, "goal", None)
            if goal is not None:
                self.goal_error = math.hypot(goal[0] - pose.x, goal[1] - pose.y)
        if self._sim is not None and self.cycles % self.config.clearance_every == 0:
            self.min_clearance = min(self.min_clearance, self.clearance(pose))

    def clearance(self, pose: Pose2D) -> float:
        """Distance of the body rectangle at ``pose`` to walls and blocking obstacles (negative = overlap)."""
        sim = self._sim
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        ox = pose.x + c * self.outline[:, 0] - s * self.outline[:, 1]
        oy = pose.y + s * self.outline[:, 0] + c * self.outline[:, 1]
        best = math.inf
        raster = sim.scene.raster
        walls = raster.sample(raster.clearance, ox, oy)
        best = min(best, float(np.min(walls)))
        robot = self.context.robot
        rects = sim.scene.blockers_at(sim.time, robot.max_step, robot.top_height)
        if len(rects):
            near = np.hypot(rects[:, 0] - pose.x, rects[:, 1] - pose.y) < np.hypot(rects[:, 2], rects[:, 3]) + 1.5
            for cx, cy, hl, hw, yaw in rects[near, :5]:
                # obstacle outline vs robot rectangle, and robot outline vs obstacle rectangle
                frame = Pose2D(float(cx), float(cy), float(yaw))
                robot_pts = to_body(np.column_stack((ox, oy)), frame)
                d1 = float(rectangle_distance(robot_pts, float(hl), float(hw)).min())
                obs_outline = footprint_perimeter(2 * float(hl), 2 * float(hw), 0.025)
                ocx = cx + math.cos(yaw) * obs_outline[:, 0] - math.sin(yaw) * obs_outline[:, 1]
                ocy = cy + math.sin(yaw) * obs_outline[:, 0] + math.cos(yaw) * obs_outline[:, 1]
                d2 = float(rectangle_distance(to_body(np.column_stack((ocx, ocy)), pose), *self.half).min())
                best = min(best, d1, d2)
        return best

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {"path_length_m": round(self.travelled, 4)} if self.truth is not None else {}
        if self.first is not None and self.last is not None:
            # what the driving added to the straight line from where it started to where it stopped:
            # the policy's own share of the path length, apart from where the pose estimate stopped it
            out["path_excess_m"] = round(self.travelled - self.last.distance_to(self.first), 4)
        if self.errors:
            arr = np.asarray(self.errors)
            out["tracking_error_m"] = round(float(arr.mean()), 4)
            out["tracking_error_max_m"] = round(float(arr.max()), 4)
        if self.goal_error is not None:
            out["goal_error_m"] = round(self.goal_error, 4)
        if self._sim is not None:
            out["collisions"] = int(self._sim.stats.collisions)
            out["min_clearance_m"] = round(self.min_clearance, 4) if math.isfinite(self.min_clearance) else None
        return out


class MissionEnd(Device):
    """Ends the run when the navigation mission is over (goal reached or given up): a finite source that finishes then."""

    name: ClassVar[str] = "mission-end"
    finite: ClassVar[bool] = True

    class Config(PluginConfig):
        fusion: str = Field("fusion", description="instance id of the fusion policy whose mission ends the run")
        linger_s: float = Field(1.0, ge=0, description="keep running this long after the mission ended, s")

    config: Config

    def on_configure(self) -> None:
        self._ended_at: float | None = None
        self._now = 0.0

    def read(self, until: float) -> Sequence[Message]:
        self._now = until
        fusion = self.context.instances.get(self.config.fusion)
        if self._ended_at is None and getattr(fusion, "finished", False):
            self._ended_at = until
        return ()

    def finished(self) -> bool:
        return self._ended_at is not None and self._now - self._ended_at >= self.config.linger_s


PLUGINS = [NavigationMonitor, MissionEnd]
