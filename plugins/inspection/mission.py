"""The inspection mission: a fusion-kind plugin that runs a patrol as an explicit state machine.

States: ``idle``, ``driving``, ``at_checkpoint``, ``avoiding``, ``alarm_hold``, ``returning``,
``done``, ``aborted``. Every transition is logged (Python log, the monitor's record, and
:attr:`InspectionMission.transitions`) with its time, chainage and reason.

- **Route and checkpoints**: the route is a polyline in the SLAM map frame (``route``,
  ``route_file``, or a straight line of ``length_m`` along the start heading) whose first point
  is at trench chainage ``start_chainage_m``. Checkpoints are given by chainage (``checkpoints``
  and/or one every ``checkpoint_every_m``), each with actions: ``stop``, ``capture-ir``,
  ``capture-hd``, ``capture-depth``, ``sample`` (stay ``sample_s`` seconds). The monitor samples
  continuously while driving. At the route's end the robot returns to the start
  (``return_to_start``).
- **Alarms** (from the ``inspection-monitor`` instance ``monitor``): ``note`` changes nothing;
  ``stop-and-hold`` stops the robot until the alarm drops below the level that caused the hold,
  or ``hold_timeout_s`` passes (then ``on_hold_timeout``: return, continue, or abort);
  ``return-to-start`` abandons the rest of the route; ``do-not-enter`` (a flooded section) marks
  the route from ``flooded_retreat_m`` before the alarm's chainage as closed, skips the
  checkpoints beyond it and returns to the start.
- **Navigation**: each leg (to the next checkpoint, the route end or the start) is delegated to a
  fusion policy (``traditional`` or ``proposed``, plugins/controllers) through its
  ``set_goal(x, y)``: either an existing instance (``navigation``) or one built here
  (``navigation_type`` + ``navigation_params``). Its ``mode == "avoid"`` shows as ``avoiding``.
  Without a delegate a built-in route follower (pure pursuit on the route with a stop for
  anything in the path ahead, shown as ``avoiding`` while blocked) drives, so the mission also
  runs on the loopback devices. Its commands pass the same
  :class:`~trenchbot.plugins.controllers.safety.SafetyGuard` as the fusion policies', against an
  :class:`~trenchbot.plugins.controllers.obstacle_layer.ObstacleLayer` of the scans (the depth
  camera's returns held until it sees them free).
- **Overhead obstacles** (what only the depth camera sees, such as a cable hanging across the
  channel between the LIDAR plane and the robot's top): when a leg ends blocked by one (the
  delegate's ``blocked_by``), or the built-in follower is stopped before one, the mission records
  "blocked by an overhead obstacle at X m" (X: the obstacle's chainage) in its transitions, the
  monitor's record and ``mission.blocked`` in the summary, then does ``on_overhead_obstacle``:
  ``return-to-start`` (default: a cable does not move away by itself), ``wait`` (retry the leg every
  ``leg_retry_s``, as for any failed leg) or ``abort``.
"""

from __future__ import annotations

import enum
import logging
import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.kinds import ControlInput, FusionPolicy
from trenchbot.core.messages import Pose2D, VelocityCommand, wrap_angle
from trenchbot.core.plugin import LifecycleState, Plugin, PluginConfig, PluginKind
from trenchbot.plugins.inspection.alarms import Action, AlarmEvent
from trenchbot.plugins.inspection.route import Route

log = logging.getLogger("trenchbot.inspection.mission")


class MissionState(enum.StrEnum):
    IDLE = "idle"
    DRIVING = "driving"
    AT_CHECKPOINT = "at_checkpoint"
    AVOIDING = "avoiding"
    ALARM_HOLD = "alarm_hold"
    RETURNING = "returning"
    DONE = "done"
    ABORTED = "aborted"


CheckpointAction = Literal["stop", "capture-ir", "capture-hd", "capture-depth", "sample"]
DEFAULT_ACTIONS: tuple[CheckpointAction, ...] = ("stop", "capture-ir", "capture-hd", "sample")


class CheckpointSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    chainage_m: float
    name: str = ""
    actions: list[CheckpointAction] = Field(default_factory=lambda: list(DEFAULT_ACTIONS))
    sample_s: float = Field(5.0, ge=0)


class InspectionMission(FusionPolicy):
    """Patrol a trench route with checkpoints; stop, hold or return on alarms; delegate driving."""

    name: ClassVar[str] = "inspection-mission"

    class Config(PluginConfig):
        route: list[tuple[float, float]] | None = Field(None, description="route polyline, SLAM map frame")
        route_file: str | None = None
        length_m: float = Field(30.0, gt=0, description="straight route length when no route is given")
        start_chainage_m: float = Field(0.0, description="trench chainage of the route's first point")
        checkpoints: list[CheckpointSpec] = Field(default_factory=list)
        checkpoint_every_m: float | None = Field(None, gt=0)
        checkpoint_actions: list[CheckpointAction] = Field(default_factory=lambda: list(DEFAULT_ACTIONS))
        checkpoint_sample_s: float = Field(5.0, ge=0)
        return_to_start: bool = True
        monitor: str | None = Field("monitor", description="instance id of the inspection-monitor observer")
        navigation: str | None = Field(None, description="instance id of a fusion policy to delegate legs to")
        navigation_type: str | None = Field(None, description="or build one: fusion plugin name (proposed...)")
        navigation_params: dict[str, Any] = Field(default_factory=dict)
        hold_timeout_s: float = Field(60.0, gt=0)
        on_hold_timeout: Literal["return-to-start", "continue", "abort"] = "return-to-start"
        flooded_retreat_m: float = Field(1.0, ge=0, description="close the route this far before the water")
        arrive_tolerance_m: float = Field(0.15, gt=0)
        start_delay_s: float = Field(0.0, ge=0)
        stuck_timeout_s: float = Field(60.0, gt=0, description="abort after no progress for this long")
        leg_retries: int = Field(20, ge=0, description="a delegated leg that fails (a goal occupied by someone "
                                 "passing) is planned again this many times before the mission aborts")
        leg_retry_s: float = Field(3.0, ge=0, description="wait before planning a failed leg again")
        speed: float | None = Field(None, gt=0, description="built-in follower speed; default robot cruise")
        lookahead_m: float = Field(0.6, gt=0)
        stop_distance_m: float = Field(0.3, gt=0, description="built-in follower: stop for obstacles this near")
        centre_on_walls: bool = Field(True, description="built-in follower: steer by the trench walls in the scan")
        on_overhead_obstacle: Literal["return-to-start", "wait", "abort"] = Field(
            "return-to-start", description="blocked by an obstacle only the depth camera sees (a hanging cable): "
            "return to the start (skipping the checkpoints beyond), wait (retry the leg every leg_retry_s, up to "
            "leg_retries), or abort",
        )
        scan_fusion: str | None = Field(
            "scan-fusion", description="built-in follower: instance id of the LIDAR/depth fusion stage (which slots "
            "the depth camera filled: held in its obstacle layer)",
        )
        pseudo_laser: str | None = Field(
            "pseudo-laser", description="built-in follower: instance id of the pseudo-laser stage (the camera's "
            "blind range)",
        )
        guard_stop_distance_m: float = Field(
            0.15, ge=0, description="built-in follower: the safety guard stops this far before an obstacle ahead, m"
        )

    config: Config

    @classmethod
    def contract_setup(cls, context: RuntimeContext) -> dict[str, Any]:
        return {"monitor": None}

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self) -> None:
        c = self.config
        if c.route_file:
            self.route = Route.from_file(c.route_file)
            if c.start_chainage_m:
                self.route.start_chainage = c.start_chainage_m
        elif c.route:
            self.route = Route(np.asarray(c.route, dtype=float), c.start_chainage_m)
        else:
            self.route = Route.straight(c.length_m, start_chainage=c.start_chainage_m)
        self.checkpoints = self._checkpoints()
        self.mission_state = MissionState.IDLE
        self.transitions: list[dict[str, Any]] = []
        self.done_checkpoints: list[str] = []
        self.skipped_checkpoints: list[str] = []
        self.flooded_from: float | None = None
        self.alarm_actions: list[dict[str, Any]] = []
        self._resume_state = MissionState.DRIVING
        self._hold: AlarmEvent | None = None
        self._hold_since = 0.0
        self._cp_index = 0
        self._cp_until: float | None = None
        self._leg_target: float | None = None
        self._leg_stats: list[dict[str, Any]] = []
        self._progress = (math.inf, 0.0)  # (distance to target, stamp) of the last real progress
        self._leg_failures = 0  # consecutive failed attempts at the current target
        self._retry_at = -math.inf
        self.leg_retries_used = 0
        self._chainage = self.route.start_chainage
        self._furthest = self.route.start_chainage
        self._t = 0.0
        self._last_pose: Pose2D | None = None
        self.travelled = 0.0
        self._started: float | None = None
        self._finished: float | None = None
        self.nav: FusionPolicy | None = None
        self._own_nav = False
        self.blocked: list[dict[str, Any]] = []  # overhead obstacles that ended a leg
        self._follower_blocked = False
        self._setup_follower_guard()
        if c.navigation_type:
            from trenchbot.core.registry import default_registry

            cls = default_registry().get(PluginKind.FUSION, c.navigation_type)
            if issubclass(cls, InspectionMission):
                raise ConfigError("an inspection mission cannot delegate to another one", key_path="navigation_type")
            nav_id = f"{self.instance_id}-navigation"
            self.nav = cls(c.navigation_params, context=self.context, instance_id=nav_id)
            self.context.instances.setdefault(nav_id, self.nav)
            self._own_nav = True
            self.nav.configure()

    def _setup_follower_guard(self) -> None:
        """The built-in follower's safety guard and obstacle layer (as the fusion policies have them)."""
        from trenchbot.plugins.controllers.limits import MotionLimits
        from trenchbot.plugins.controllers.obstacle_layer import ObstacleLayer
        from trenchbot.plugins.controllers.safety import SafetyGuard

        robot = self.context.robot
        self.guard = SafetyGuard(length=robot.length, width=robot.width, limits=MotionLimits.from_robot(robot),
                                 margin=0.02, front_margin=self.config.guard_stop_distance_m)
        self.layer = ObstacleLayer()
        depth = robot.mount("depth") if "depth" in robot.sensors else None
        self._camera = (depth.x, depth.y) if depth is not None else (0.0, 0.0)
        self._see_through_stamp = math.nan

    def _checkpoints(self) -> list[CheckpointSpec]:
        c = self.config
        cps = list(c.checkpoints)
        if c.checkpoint_every_m:
            at = self.route.start_chainage + c.checkpoint_every_m
            while at < self.route.end_chainage - c.arrive_tolerance_m:
                cps.append(CheckpointSpec(chainage_m=round(at, 6), actions=list(c.checkpoint_actions),
                                          sample_s=c.checkpoint_sample_s))
                at += c.checkpoint_every_m
        for i, cp in enumerate(cps):
            if not self.route.start_chainage <= cp.chainage_m <= self.route.end_chainage:
                raise ConfigError(
                    f"checkpoint at chainage {cp.chainage_m} m is off the route "
                    f"({self.route.start_chainage:g}-{self.route.end_chainage:g} m)",
                    source=self.instance_id, key_path=f"checkpoints.{i}",
                )
            if not cp.name:
                cp.name = f"cp-{cp.chainage_m:g}m"
        return sorted(cps, key=lambda cp: cp.chainage_m)

    def on_activate(self) -> None:
        from trenchbot.plugins.inspection.monitor import InspectionMonitor

        self.monitor: InspectionMonitor | None = None
        if self.config.monitor:
            self.monitor = self.context.instance(self.config.monitor, InspectionMonitor)
        if self.config.navigation:
            self.nav = self.context.instance(self.config.navigation, FusionPolicy)
        if self._own_nav and self.nav is not None:
            self.nav.activate()
        if self.nav is not None and not callable(getattr(self.nav, "set_goal", None)):
            raise ConfigError(
                f"navigation policy {self.nav.instance_id!r} ({self.nav.name}) has no set_goal(x, y)",
                source=self.instance_id,
            )

    def end_of_run(self) -> None:
        """The run is ending: a mission that is not done is aborted (called by the monitor, then here)."""
        if self.mission_state not in (MissionState.DONE, MissionState.ABORTED):
            self._close_leg()
            self._transition(MissionState.ABORTED, f"run ended in state {self.mission_state.value}")

    def on_deactivate(self) -> None:
        self.end_of_run()
        if self._own_nav and self.nav is not None and self.nav.state is LifecycleState.ACTIVE:
            self.nav.deactivate()

    def on_close(self) -> None:
        nav = getattr(self, "nav", None)
        if getattr(self, "_own_nav", False) and isinstance(nav, Plugin):
            nav.close()

    # ------------------------------------------------------------------ state machine

    def _transition(self, new: MissionState, reason: str) -> None:
        old = self.mission_state
        if new == old:
            return
        self.mission_state = new
        entry = {"t": self._t, "from": old.value, "to": new.value, "reason": reason, "chainage_m": self._chainage}
        self.transitions.append(entry)
        log.info("mission %s -> %s at %.1f s, chainage %.2f m: %s", old.value, new.value, self._t, self._chainage,
                 reason)
        if self.monitor is not None:
            self.monitor.log_state(self._t, old.value, new.value, reason, self._chainage)
        if new in (MissionState.DONE, MissionState.ABORTED):
            self._finished = self._t
            if self.state is LifecycleState.ACTIVE:
                self.context.request_stop(f"inspection mission {new.value}: {reason}")

    @property
    def leg_state(self) -> MissionState:
        """The state a leg runs in (``driving`` outbound, ``returning`` back)."""
        return self._resume_state

    def step(self, inputs: ControlInput) -> VelocityCommand:
        t = inputs.stamp
        self._t = t
        pose = inputs.pose
        if self._last_pose is not None:
            self.travelled += pose.distance_to(self._last_pose)
        self._last_pose = pose
        self._chainage = self.route.chainage(pose.x, pose.y)
        self._furthest = max(self._furthest, self._chainage)
        stop = VelocityCommand(t, 0.0, 0.0)
        if self.monitor is not None:
            for event in self.monitor.take_events():
                self._on_alarm(event)
        s = self.mission_state
        if s in (MissionState.DONE, MissionState.ABORTED):
            return stop
        if s is MissionState.IDLE:
            if t < self.config.start_delay_s:
                return stop
            self._started = t
            self._transition(MissionState.DRIVING, "mission start")
            self._resume_state = MissionState.DRIVING
        if self.mission_state is MissionState.ALARM_HOLD:
            return self._holding(t, stop)
        if self.mission_state is MissionState.AT_CHECKPOINT:
            return self._at_checkpoint(t, stop)
        return self._drive(inputs)

    # ------------------------------------------------------------------ alarms

    def _on_alarm(self, event: AlarmEvent) -> None:
        s = self.mission_state
        if event.change == "raised":
            action = Action(event.action)
            if action is not Action.NOTE:
                self.alarm_actions.append({"t": self._t, "rule": event.rule, "level": event.level,
                                           "action": action.value, "state": s.value})
            if s in (MissionState.DONE, MissionState.ABORTED):
                return
            if action is Action.DO_NOT_ENTER:
                if self._resume_state is MissionState.RETURNING:
                    return  # water on the way back: the way out was passable; keep going
                at = event.chainage_m if event.chainage_m is not None else self._chainage
                self.flooded_from = at - self.config.flooded_retreat_m
                self._skip_checkpoints_beyond(self.flooded_from, "flooded section")
                self._start_return(f"{event.rule} {event.level} ({event.value:.3g} {event.unit}): "
                                   f"flooded from chainage {self.flooded_from:.1f} m, do not enter")
            elif action is Action.RETURN_TO_START:
                if self._resume_state is not MissionState.RETURNING:
                    self._skip_checkpoints_beyond(-math.inf, "returned early")
                    self._start_return(f"{event.rule} {event.level} ({event.value:.3g} {event.unit})")
            elif action is Action.STOP_AND_HOLD and s is not MissionState.ALARM_HOLD:
                if self._resume_state is MissionState.RETURNING:
                    return  # already on the way out: holding would keep the robot in the hazard
                self._hold = event
                self._hold_since = self._t
                self._transition(MissionState.ALARM_HOLD,
                                 f"{event.rule} {event.level} ({event.value:.3g} {event.unit}): stop and hold")
        elif s is MissionState.ALARM_HOLD and self._hold is not None and event.rule == self._hold.rule:
            rule_level = self.monitor.active_alarms().get(event.rule) if self.monitor else None
            still_holding = rule_level is not None and rule_level[1] == Action.STOP_AND_HOLD.value
            if not still_holding:
                self._hold = None
                self._transition(self._resume_state, f"{event.rule} {event.change} ({event.value:.3g}): resume")
                self._progress = (math.inf, self._t)

    def _holding(self, t: float, stop: VelocityCommand) -> VelocityCommand:
        if t - self._hold_since < self.config.hold_timeout_s:
            return stop
        rule = self._hold.rule if self._hold else "alarm"
        self._hold = None
        what = self.config.on_hold_timeout
        reason = f"{rule} still active after {self.config.hold_timeout_s:g} s hold"
        if what == "abort":
            self._transition(MissionState.ABORTED, reason)
        elif what == "continue":
            self._transition(self._resume_state, reason + ": continue")
            self._progress = (math.inf, t)
        else:
            self._skip_checkpoints_beyond(-math.inf, "returned after a hold")
            self._start_return(reason)
        return stop

    def _skip_checkpoints_beyond(self, chainage: float, why: str) -> None:
        for cp in self.checkpoints[self._cp_index:]:
            if cp.chainage_m > chainage and cp.name not in self.skipped_checkpoints:
                self.skipped_checkpoints.append(cp.name)
                if self.monitor is not None:
                    self.monitor.log_checkpoint(self._t, cp.name, "skipped", cp.chainage_m, reason=why)
        self._cp_index = len(self.checkpoints)

    def _start_return(self, reason: str) -> None:
        self._close_leg()
        if not self.config.return_to_start:
            self._transition(MissionState.ABORTED if self.flooded_from is not None else MissionState.DONE,
                             reason + " (return_to_start is off)")
            return
        self._resume_state = MissionState.RETURNING
        self._transition(MissionState.RETURNING, reason)
        self._progress = (math.inf, self._t)

    # ------------------------------------------------------------------ checkpoints

    def _next_target(self) -> tuple[float, CheckpointSpec | None]:
        if self._resume_state is MissionState.RETURNING:
            return self.route.start_chainage, None
        while self._cp_index < len(self.checkpoints):
            cp = self.checkpoints[self._cp_index]
            if cp.chainage_m > self._chainage - self.config.arrive_tolerance_m:
                return cp.chainage_m, cp
            self._cp_index += 1  # passed already
        end = self.route.end_chainage
        if self.flooded_from is not None:
            end = min(end, self.flooded_from)
        return end, None

    def _arrive_checkpoint(self, cp: CheckpointSpec) -> None:
        self._close_leg()
        self._transition(MissionState.AT_CHECKPOINT, f"reached {cp.name}")
        kinds = [a.split("-", 1)[1] for a in cp.actions if a.startswith("capture-")]
        if self.monitor is not None:
            self.monitor.log_checkpoint(self._t, cp.name, "arrived", self._chainage, actions=list(cp.actions))
            if kinds:
                self.monitor.request_capture(kinds, cp.name)
        dwell = cp.sample_s if "sample" in cp.actions else 0.0
        if "stop" not in cp.actions and dwell == 0:
            dwell = 0.0
        self._cp_until = self._t + dwell

    def _at_checkpoint(self, t: float, stop: VelocityCommand) -> VelocityCommand:
        if self._cp_until is not None and t < self._cp_until:
            return stop
        cp = self.checkpoints[self._cp_index]
        self.done_checkpoints.append(cp.name)
        if self.monitor is not None:
            self.monitor.log_checkpoint(t, cp.name, "left", self._chainage)
        self._cp_index += 1
        self._cp_until = None
        self._transition(MissionState.DRIVING, f"{cp.name} done")
        self._progress = (math.inf, t)
        return stop

    # ------------------------------------------------------------------ driving

    def _drive(self, inputs: ControlInput) -> VelocityCommand:
        t = inputs.stamp
        target, cp = self._next_target()
        remaining = abs(target - self._chainage)
        at_start = self._resume_state is MissionState.RETURNING
        if remaining <= self.config.arrive_tolerance_m:
            return self._arrived(t, cp, at_start)
        if t < self._retry_at:
            return VelocityCommand(t, 0.0, 0.0)
        if self._leg_target is None or abs(self._leg_target - target) > 1e-9:
            progress = self._progress
            self._open_leg(target, inputs.pose)
            if self._leg_failures:
                self._progress = progress  # a retry is not progress: the stuck timer runs on
        if remaining < self._progress[0] - 0.05:
            self._progress = (remaining, t)
        elif t - self._progress[1] > self.config.stuck_timeout_s:
            self._transition(MissionState.ABORTED, f"no progress towards chainage {target:.1f} m for "
                                                   f"{self.config.stuck_timeout_s:g} s")
            return VelocityCommand(t, 0.0, 0.0)
        if self.nav is not None:
            command = self.nav.step(inputs)
            if getattr(self.nav, "finished", False):
                if getattr(self.nav, "success", False):
                    return self._arrived(t, cp, at_start)
                failure = getattr(self.nav, "failure", None) or "navigation failed"
                self._close_leg()
                blocked = getattr(self.nav, "blocked_by", None)
                if isinstance(blocked, dict) and "x" in blocked and "y" in blocked:
                    origin = getattr(self.nav, "origin", None)
                    point = Pose2D(float(blocked["x"]), float(blocked["y"]), 0.0)
                    if isinstance(origin, Pose2D):
                        point = origin.inverse().compose(point)  # planning frame -> SLAM map frame
                    if self._overhead_block(t, point.x, point.y):
                        return VelocityCommand(t, 0.0, 0.0)
                if self._leg_failures < self.config.leg_retries:
                    self._leg_failures += 1
                    self.leg_retries_used += 1
                    self._retry_at = t + self.config.leg_retry_s
                    log.warning("leg to chainage %.1f m failed (%s): planning it again in %g s (%d of %d)",
                                target, failure, self.config.leg_retry_s, self._leg_failures,
                                self.config.leg_retries)
                    return VelocityCommand(t, 0.0, 0.0)
                self._transition(MissionState.ABORTED, f"navigation: {failure} ({self._leg_failures} retries)")
                return VelocityCommand(t, 0.0, 0.0)
            avoiding = getattr(self.nav, "mode", "") == "avoid"
        else:
            command, avoiding = self._follow(inputs, target)
        if avoiding and self.mission_state is not MissionState.AVOIDING:
            self._transition(MissionState.AVOIDING, "obstacle on the path")
        elif not avoiding and self.mission_state is MissionState.AVOIDING:
            self._transition(self._resume_state, "path clear")
        return command

    def _overhead_block(self, t: float, x: float, y: float) -> bool:
        """Blocked by an overhead obstacle at (x, y) (SLAM map frame): record it and do
        ``on_overhead_obstacle``. True when that ends the leg here (return or abort), False to wait."""
        at = self.route.chainage(x, y)
        message = f"blocked by an overhead obstacle at {at:.2f} m"
        what = self.config.on_overhead_obstacle
        self.blocked.append({"t": round(t, 3), "chainage_m": round(at, 3), "x": round(x, 3), "y": round(y, 3),
                             "action": what, "message": message})
        log.warning("%s (%s)", message, what)
        if what == "abort":
            self._transition(MissionState.ABORTED, message)
            return True
        if what == "return-to-start" and self._resume_state is not MissionState.RETURNING:
            self._skip_checkpoints_beyond(-math.inf, message)
            self._start_return(message)
            return True
        if self.monitor is not None:
            self.monitor.log_state(t, self.mission_state.value, self.mission_state.value, f"{message}: waiting",
                                   self._chainage)
        return False

    def _arrived(self, t: float, cp: CheckpointSpec | None, at_start: bool) -> VelocityCommand:
        self._leg_failures = 0
        stop = VelocityCommand(t, 0.0, 0.0)
        if cp is not None:
            self._arrive_checkpoint(cp)
            return stop
        if at_start:
            self._close_leg()
            self._transition(MissionState.DONE, "back at the start")
            return stop
        if self.config.return_to_start:
            why = "route end" if self.flooded_from is None else "flooded section ahead"
            self._start_return(f"{why} at chainage {self._chainage:.1f} m")
        else:
            self._close_leg()
            self._transition(MissionState.DONE, "route end")
        return stop

    def _open_leg(self, target: float, pose: Pose2D) -> None:
        self._close_leg()
        self._leg_target = target
        self._progress = (math.inf, self._t)
        if self.nav is not None:
            goal = self.route.point_at(target)
            origin = getattr(self.nav, "origin", None)  # navigation's planning frame vs the SLAM map
            if isinstance(origin, Pose2D):
                goal_pose = origin.compose(Pose2D(float(goal[0]), float(goal[1]), 0.0))
                goal = np.array([goal_pose.x, goal_pose.y])
            self.nav.set_goal(float(goal[0]), float(goal[1]))

    def _close_leg(self) -> None:
        if self._leg_target is None:
            return
        if self.nav is not None:
            try:
                stats = dict(self.nav.stats())
            except Exception as exc:
                stats = {"error": str(exc)}
            stats["target_chainage_m"] = self._leg_target
            self._leg_stats.append(stats)
        self._leg_target = None

    def _follow(self, inputs: ControlInput, target: float) -> tuple[VelocityCommand, bool]:
        """Built-in route follower: pure pursuit on the route towards ``target`` chainage."""
        c = self.config
        robot = self.context.robot
        t, pose = inputs.stamp, inputs.pose
        direction = 1.0 if target >= self._chainage else -1.0
        travel = self.route.heading_at(self._chainage) + (0.0 if direction > 0 else math.pi)
        heading_err = wrap_angle(travel - pose.yaw)
        speed = c.speed or robot.cruise_speed
        remaining = abs(target - self._chainage)
        v = min(speed, max(0.05, 0.8 * remaining))
        if abs(heading_err) > 1.2:  # facing the wrong way (the turn for the way back): turn on the spot
            return VelocityCommand(t, 0.0, math.copysign(min(robot.max_angular_speed, 0.6), heading_err)), False
        obstacles = self._update_layer(inputs)
        blocked = self._blocked(inputs)
        if blocked:
            return VelocityCommand(t, 0.0, 0.0), True
        walls = self._centre_line(inputs) if c.centre_on_walls else None
        if walls is not None:
            slope, offset = walls  # the trench centre line y = slope * x + offset, robot frame
            err = math.atan2(slope * c.lookahead_m + offset, c.lookahead_m)
        else:
            goal = self.route.point_at(self._chainage + direction * c.lookahead_m)
            err = wrap_angle(math.atan2(goal[1] - pose.y, goal[0] - pose.x) - pose.yaw)
        curvature = 2.0 * math.sin(err) / max(c.lookahead_m, 1e-6)
        w = max(-robot.max_angular_speed, min(robot.max_angular_speed, v * curvature))
        command, reason = self.guard.filter(t, pose, VelocityCommand(t, v * math.cos(err), w), obstacles)
        if reason != "imminent collision":
            self._follower_blocked = False
            return command, False
        point = self._overhead_ahead(pose)
        if point is not None and not self._follower_blocked:
            self._follower_blocked = True
            self._overhead_block(t, float(point[0]), float(point[1]))
        return command, True

    def _update_layer(self, inputs: ControlInput) -> np.ndarray:
        """Fuse the latest scan into the follower's obstacle layer; the occupied points within 3 m (SLAM map frame)."""
        from trenchbot.plugins.controllers.geometry import mount_pose
        from trenchbot.plugins.controllers.navigation import camera_view

        pose, scan = inputs.pose, inputs.scan
        if scan is not None:
            frame = scan.header.frame_id
            mount = Pose2D() if frame.startswith("base_link") else mount_pose(self.context.robot.mount("lidar"))
            stage = self.context.instances.get(self.config.scan_fusion or "")
            pseudo_laser = self.context.instances.get(self.config.pseudo_laser or "")
            held, see_through = camera_view(stage, scan, pseudo_laser)
            pseudo = getattr(stage, "pseudo", None)
            stamp = float(pseudo.header.stamp) if see_through is not None and pseudo is not None else math.nan
            if stamp == self._see_through_stamp:
                see_through = None
            elif see_through is not None:
                self._see_through_stamp = stamp
            blind = getattr(pseudo_laser, "blind_range_m", None)
            self.layer.update(pose.compose(mount), scan, held=held,
                              held_origin=self._camera if held is not None else None,
                              held_blind=float(blind) if isinstance(blind, int | float) else 0.6,
                              see_through=see_through)
        return self.layer.occupied_points((pose.x, pose.y), 3.0)

    def _overhead_ahead(self, pose: Pose2D) -> np.ndarray | None:
        """The nearest held (depth-camera-only) obstacle point in the body's lane within 1 m ahead, or None."""
        layer = self.layer
        rows, cols = np.nonzero(layer.occupied_mask() & np.isfinite(layer.held_hit))
        if len(rows) == 0:
            return None
        res = layer.resolution
        pts = np.column_stack(((cols + layer.origin[0] + 0.5) * res, (rows + layer.origin[1] + 0.5) * res))
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        dx, dy = pts[:, 0] - pose.x, pts[:, 1] - pose.y
        ahead, side = c * dx + s * dy, -s * dx + c * dy
        robot = self.context.robot
        lane = (ahead > 0) & (ahead < robot.length / 2 + 1.0) & (np.abs(side) < robot.width / 2 + 0.05)
        if not lane.any():
            return None
        k = np.nonzero(lane)[0]
        return pts[k[int(np.argmin(ahead[k]))]]

    def _centre_line(self, inputs: ControlInput) -> tuple[float, float] | None:
        """The trench centre line (slope, offset) in the robot frame from walls on both sides of the scan."""
        scan = inputs.scan
        if scan is None:
            return None
        mount = self.context.robot.mount("lidar")
        pts = scan.points()
        if len(pts) < 20:
            return None
        x = pts[:, 0] + mount.x
        y = pts[:, 1] + mount.y
        near = (x > -0.5) & (x < 2.0)
        fits = []
        for side in (1.0, -1.0):
            sel = near & (side * y > self.context.robot.width / 2 + 0.05) & (side * y < 1.5)
            if np.count_nonzero(sel) < 8:
                return None
            fits.append(np.polyfit(x[sel], y[sel], 1))
        (a1, b1), (a2, b2) = fits
        if abs(a1 - a2) > 0.2:  # not two parallel walls (a junction, an opening): no centring
            return None
        return float((a1 + a2) / 2), float((b1 + b2) / 2)

    def _blocked(self, inputs: ControlInput) -> bool:
        scan = inputs.scan
        if scan is None:
            return False
        robot = self.context.robot
        mount = robot.mount("lidar")
        pts = scan.points()
        if len(pts) == 0:
            return False
        x = pts[:, 0] + mount.x
        y = pts[:, 1] + mount.y
        front = robot.length / 2
        in_path = (x > front) & (x < front + self.config.stop_distance_m) & (np.abs(y) < robot.width / 2 + 0.02)
        return bool(np.count_nonzero(in_path) >= 3)

    # ------------------------------------------------------------------ statistics

    def stats(self) -> dict[str, Any]:
        legs = list(self._leg_stats)
        if self._leg_target is not None and self.nav is not None:
            try:
                legs.append({**self.nav.stats(), "target_chainage_m": self._leg_target, "open": True})
            except Exception as exc:
                legs.append({"error": str(exc)})
        out: dict[str, Any] = {
            "fusion": self.name,
            "navigation": self.nav.name if self.nav is not None else "built-in route follower",
            "mission_state": self.mission_state.value,
            "success": self.mission_state is MissionState.DONE,
            "time_s": round((self._finished if self._finished is not None else self._t) - (self._started or 0.0), 3),
            "path_length_m": round(self.travelled, 4),
            "furthest_chainage_m": round(self._furthest, 3),
            "checkpoints_done": len(self.done_checkpoints),
            "leg_retries": self.leg_retries_used,
            "checkpoints_skipped": len(self.skipped_checkpoints),
            "checkpoints_total": len(self.checkpoints),
            "flooded_from_m": self.flooded_from,
            "alarm_actions": len(self.alarm_actions),
            "overhead_blocks": len(self.blocked),
            "transitions": len(self.transitions),
        }
        if legs:
            def total(key: str) -> float:
                return float(sum(x for leg in legs if isinstance(x := leg.get(key), int | float)))

            out["legs"] = len(legs)
            for key in ("local_planner_calls", "replans", "collision_stops", "obstacle_episodes"):
                out[key] = round(total(key), 4)
            errs = [leg["tracking_error_m"] for leg in legs if isinstance(leg.get("tracking_error_m"), float)]
            maxes = [leg["tracking_error_max_m"] for leg in legs if isinstance(leg.get("tracking_error_max_m"), float)]
            out["tracking_error_m"] = round(float(np.mean(errs)), 4) if errs else None
            out["tracking_error_max_m"] = round(max(maxes), 4) if maxes else None
            out["leg_stats"] = legs
        return out

    def report(self) -> dict[str, Any]:
        """summary.json: the closed-loop fields over the whole mission, and ``mission`` (state, transitions)."""
        self.end_of_run()
        stats = self.stats()
        out: dict[str, Any] = {
            "success": stats["success"],
            "time_s": stats["time_s"],
            "path_length_m": stats["path_length_m"],
        }
        for key in ("tracking_error_m", "tracking_error_max_m", "local_planner_calls", "replans"):
            if key in stats:
                out[key] = stats[key]
        out["mission"] = {
            "state": self.mission_state.value,
            "furthest_chainage_m": stats["furthest_chainage_m"],
            "checkpoints_done": list(self.done_checkpoints),
            "checkpoints_skipped": list(self.skipped_checkpoints),
            "flooded_from_m": self.flooded_from,
            "alarm_actions": list(self.alarm_actions),
            "blocked": list(self.blocked),
            "transitions": list(self.transitions),
        }
        return out


PLUGINS = [InspectionMission]
