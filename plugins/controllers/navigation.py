"""What both fusion policies share: one mission from the SLAM pose to a goal.

Each control cycle (:meth:`NavigationPolicy.step`):

1. the SLAM pose is moved to the planning frame (``initial_pose`` composed with it: the pose of the
   SLAM map's origin in the prior map), and the latest scan is fused into the
   :class:`~trenchbot.plugins.controllers.obstacle_layer.ObstacleLayer`;
2. on the first cycle the global planner (instance ``planner``) plans on the prior map (``map``, a
   ROS map_server YAML such as ``trenchbot world map`` writes) or, without one, on the SLAM map;
3. the goal check, then the policy's own :meth:`navigate` (``traditional`` or ``proposed``);
4. the safety guard (imminent collision, pose lost) may replace the command by a stop;
5. statistics: time, distance travelled, tracking error against the global path (outside obstacle
   detours), local planner calls, replans, stops.

With ``end_run`` the policy ends the run itself (``context.request_stop``) ``end_run_after_s`` after
its mission is over, goal reached or given up; the reason shows as ``stop_reason`` in the summary.

*New* obstacles are the layer's cells that the static map (the prior map, or the SLAM map the
global path was planned on) does not explain, nor (``side_structure``, without a prior map) the
current SLAM map's cells outside the global path's corridor. One that lies on the global path ahead starts an
*obstacle episode*: the path points within one robot length of it are the detour zone, the first
path point beyond it the local goal.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree
from trenchbot.core.errors import ConfigError, ControllerError, GoalOccupied, PlanningError, StartOccupied
from trenchbot.core.kinds import ControlInput, Controller, FusionPolicy, Planner, PlanResult, Slam
from trenchbot.core.mapio import load_map
from trenchbot.core.messages import (
    FloatArray,
    FusedScan,
    Header,
    LaserScan,
    OccupancyGrid,
    Path,
    Pose2D,
    ScanSource,
    VelocityCommand,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.controllers.geometry import PathCursor, densify, mount_pose, to_body, to_parent
from trenchbot.plugins.controllers.limits import MotionLimits
from trenchbot.plugins.controllers.obstacle_layer import ObstacleLayer, StaticMask
from trenchbot.plugins.controllers.safety import SafetyGuard

PATH_SPACING = 0.05


def clear_disc(grid: OccupancyGrid, x: float, y: float, radius: float) -> OccupancyGrid:
    """A copy of ``grid`` with the cells within ``radius`` of (x, y) free."""
    data = grid.data.copy()
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width]
    cx = grid.origin.x + (cols + 0.5) * grid.resolution
    cy = grid.origin.y + (rows + 0.5) * grid.resolution
    data[(cx - x) ** 2 + (cy - y) ** 2 <= radius * radius] = 0
    return OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id, stamp=grid.stamp)


def grow_obstacles(grid: OccupancyGrid, margin: float) -> OccupancyGrid:
    """A copy of ``grid`` with every cell within ``margin`` of an occupied cell occupied (``grid`` itself
    when the margin is under half a cell or nothing is occupied)."""
    cells = margin / grid.resolution
    if cells < 0.5:
        return grid
    occupied = grid.occupied_mask()
    if not occupied.any():
        return grid
    from scipy.ndimage import distance_transform_edt

    near = distance_transform_edt(~occupied) <= cells + 1e-9
    data = grid.data.copy()
    data[near & ~occupied] = 100
    return OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id, stamp=grid.stamp)


def pad_to_include(grid: OccupancyGrid, x: float, y: float, *, margin: float) -> OccupancyGrid:
    """``grid`` grown with unknown cells (-1) so that (x, y) lies at least ``margin`` inside it."""
    res = grid.resolution
    x0, y0 = grid.origin.x, grid.origin.y
    x1, y1 = x0 + grid.width * res, y0 + grid.height * res
    left = max(0, math.ceil((x0 - (x - margin)) / res))
    right = max(0, math.ceil(((x + margin) - x1) / res))
    below = max(0, math.ceil((y0 - (y - margin)) / res))
    above = max(0, math.ceil(((y + margin) - y1) / res))
    if not (left or right or below or above):
        return grid
    data = np.pad(grid.data, ((below, above), (left, right)), constant_values=-1)
    origin = Pose2D(x0 - left * res, y0 - below * res, grid.origin.yaw)
    return OccupancyGrid(res, origin, data, frame_id=grid.frame_id, stamp=grid.stamp)


HOLD_GAP = 0.15  # a depth return is held where the LIDAR's return on its slot lies this much farther (or none)


def camera_view(
    stage: object, scan: LaserScan, pseudo_laser: object = None
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """What the depth camera contributed to ``scan`` when it is the output of the fusion ``stage``
    (``scan-fusion``): the slots it filled where the LIDAR saw nothing within ``HOLD_GAP`` behind its
    return (held returns: the LIDAR plane passes under or over them; a worker both see, the camera a few
    centimetres nearer at the body's edge, is the LIDAR's to clear once gone) and its own ranges on every slot (the
    see-through rays: nan where it did not look, +inf where the ``pseudo_laser`` stage saw the slot
    free), or (None, None) for a scan that is not the stage's latest. The ranges are the pseudo scan
    the stage fused (same slot layout, within its max_pseudo_age_s)."""
    last = getattr(stage, "last", None)
    if not isinstance(last, FusedScan) or last.scan is not scan or last.source.shape != scan.ranges.shape:
        return None, None
    held = np.asarray(last.source == ScanSource.DEPTH.value)
    lidar = getattr(stage, "last_lidar_ranges", None)
    if isinstance(lidar, np.ndarray) and lidar.shape == held.shape:
        with np.errstate(invalid="ignore"):
            seen_by_lidar = np.isfinite(lidar) & (lidar - scan.ranges < HOLD_GAP)
        held = held & ~seen_by_lidar
    pseudo = getattr(stage, "pseudo", None)
    max_age = getattr(getattr(stage, "config", None), "max_pseudo_age_s", 0.0)
    if (
        not isinstance(pseudo, LaserScan) or pseudo.ranges.shape != scan.ranges.shape
        or abs(pseudo.header.stamp - scan.header.stamp) > max_age
        or abs(pseudo.angle_min - scan.angle_min) > 1e-6 or abs(pseudo.angle_increment - scan.angle_increment) > 1e-9
    ):
        return held, None
    ranges = np.where(pseudo.valid_mask, pseudo.ranges, np.nan).astype(np.float64)
    free = getattr(pseudo_laser, "free_slots", None)
    if isinstance(free, np.ndarray) and free.shape == ranges.shape and getattr(pseudo_laser, "free_stamp", None) == (
        pseudo.header.stamp
    ):
        ranges[free & np.isnan(ranges)] = np.inf
    return held, ranges


class NavigationConfig(PluginConfig):
    goal: tuple[float, float] | None = Field(None, description="x, y in the planning (prior map) frame, m")
    goal_tolerance: float = Field(0.15, gt=0, description="m")
    map: str | None = Field(None, description="prior map (ROS map_server YAML); default: the SLAM map")
    initial_pose: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="pose of the SLAM map origin in the planning frame: x, y (m), yaw (rad)"
    )
    planner: str = Field("planner", description="instance id of the global planner")
    tracker: str = Field("tracker", description="instance id of the path tracker")
    local_planner: str = Field("dwa", description="instance id of the local planner")
    slam: str | None = Field("slam", description="instance id of the SLAM plugin (map, degraded state)")
    scan_fusion: str | None = Field(
        "scan-fusion", description="instance id of the LIDAR/depth fusion stage whose slot provenance marks the "
        "depth returns the obstacle layer holds (layer_hold_s); none or absent: every return is the LIDAR's",
    )
    obstacle_lookahead: float = Field(1.5, gt=0, description="watch the global path this far ahead, m")
    path_clearance: float | None = Field(
        None, gt=0, description="a new obstacle nearer the path than this blocks it, m; default width/2 + 0.1"
    )
    side_structure: bool = Field(
        True, description="without a prior map: the current SLAM map's cells beside the global path's corridor "
        "(farther than side_corridor from it) are static too, not only the map the path was planned on",
    )
    side_corridor: float | None = Field(
        None, gt=0, description="with side_structure: SLAM map cells nearer the global path than this stay out of "
        "the static map (an obstacle on the path stays new however long it has been mapped), m; default width/2 + 0.05",
    )
    clearance_m: float = Field(
        0.0, ge=0, description="global paths keep this much more room from mapped obstacles than the planner's "
        "inscribed radius: planned on the map with its obstacles grown by it, on the map itself where that finds "
        "no path or one more than clearance_detour_m longer (a gap too narrow for it) or the goal lies within it; "
        "0: off, m",
    )
    clearance_detour_m: float = Field(
        1.0, ge=0, description="with clearance_m: the path planned on the grown map is taken only while it is at "
        "most this much longer than the path on the map itself (a longer one goes far round, through unknown "
        "space or another way, because the gap is too narrow for clearance_m), m",
    )
    static_margin: float = Field(0.1, ge=0, description="points this near a static map obstacle are not new, m")
    confirm_hits: float = Field(1.5, gt=0, description="log-odds a new obstacle cell needs before it counts")
    cluster_link: float = Field(0.15, gt=0, description="new-obstacle points this close belong to one obstacle, m")
    layer_resolution: float = Field(0.05, gt=0)
    layer_size: float = Field(10.0, gt=1)
    layer_persistence_s: float = Field(3.0, gt=0, description="a cell not hit for this long is dropped, s")
    layer_hold_s: float | None = Field(
        None, ge=0, description="a cell the depth camera saw stays an obstacle this long unless the camera sees "
        "through it (LIDAR beams pass under or over what the camera sees); none: until the camera sees it free, s",
    )
    layer_unseen_hold_s: float = Field(
        10.0, gt=0, description="a held cell outside the depth camera's horizontal field of view (beside or behind "
        "the robot, where it cannot look) is dropped this long after its last hit; in the field of view it stays "
        "until seen free, s",
    )
    pseudo_laser: str | None = Field(
        "pseudo-laser", description="instance id of the depth -> pseudo-laser stage whose blind range (the "
        "camera's minimum depth, its vertical field of view) bounds where the camera's rays clear held cells",
    )
    camera_blind_m: float = Field(
        0.6, ge=0, description="the depth camera's blind range (depth along its axis) when the pseudo-laser stage "
        "gives none (no frame yet, or no stage), m",
    )
    obstacle_range: float = Field(3.0, gt=0, description="obstacle points handed to DWA and the guard, m")
    stop_margin: float = Field(0.02, ge=0, description="safety guard margin around the body, m")
    stop_distance: float = Field(
        0.15, ge=0, description="the safety guard stops the robot this far before an obstacle in its direction of "
        "travel (the front of its swept volume; stop_margin on top), m",
    )
    degraded_timeout_s: float = Field(2.0, ge=0, description="stop when SLAM is degraded this long, s")
    stuck_timeout_s: float = Field(15.0, gt=0, description="replan when no progress for this long, s")
    max_replans: int = Field(5, ge=0)
    plan_retry_s: float = Field(1.0, gt=0, description="retry a failed global plan after this, s")
    max_plan_failures: int = Field(10, ge=1, description="give up the mission after this many failed plans")
    goal_search_radius: float = Field(
        0.5, ge=0, description="a goal the planner finds occupied (within the inscribed radius of an obstacle) is "
        "replaced by the nearest free cell this close to it; 0: no replacement, m",
    )
    goal_check_s: float = Field(
        1.0, gt=0, description="how often, within goal_check_range, the goal is checked against the latest map: "
        "a goal that became occupied, or a substitute that did, is replanned (a substituted goal that became "
        "free too), s",
    )
    goal_check_range: float = Field(
        2.0, ge=0, description="check the goal only this near it (the map is sharp there; a replan from there "
        "is a short leg, not a new route), m",
    )
    max_goal_replans: int = Field(10, ge=0, description="replans for a goal that changed between free and occupied")
    detour_max_ratio: float = Field(
        3.0, gt=1, description="a path around an obstacle longer than this times the straight distance to the local "
        "goal (plus one robot length) is not used as the detour reference",
    )
    detour_refresh_s: float = Field(
        1.0, gt=0, description="while detouring, replan the reference this often when an obstacle now lies on it "
        "or none was found (the obstacle moved), s",
    )
    guard_detour_s: float = Field(
        1.0, ge=0, description="a safety stop this long while tracking makes any obstacle on the path a blockage, s"
    )
    publish: bool = Field(True, description="publish global/local paths and DWA candidates for recorders")
    publish_candidates: int = Field(9, ge=0, description="DWA rollouts published per cycle (spread over the window)")
    save_map: bool = Field(True, description="write the SLAM map to the run folder (map.yaml + map.pgm) at the end")
    end_run: bool = Field(
        False, description="end the run (context.request_stop) end_run_after_s after this mission is over, goal "
        "reached or given up; leave off for a policy that another plugin delegates legs to (inspection-mission)",
    )
    end_run_after_s: float = Field(1.0, ge=0, description="with end_run: keep running this long after the mission, s")


@dataclass(slots=True)
class Blockage:
    """A new obstacle on the global path ahead."""

    points: FloatArray  # the obstacle's points (planning frame)
    s_from: float  # arc length of the first deleted path point
    s_to: float  # arc length of the first path point kept after the deleted ones
    local_goal: tuple[float, float]


class NavigationPolicy(FusionPolicy, abc.ABC):
    """Base of the fusion policies (see the module docstring)."""

    Config: ClassVar[type[PluginConfig]] = NavigationConfig
    config: NavigationConfig

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self) -> None:
        c = self.config
        robot = self.context.robot
        self.robot = robot
        self.limits = MotionLimits.from_robot(robot)
        self.lidar = mount_pose(robot.mount("lidar"))
        depth = mount_pose(robot.mount("depth")) if "depth" in robot.sensors else Pose2D()
        self.camera = (depth.x, depth.y)  # the depth camera in base_link (the fused scan's frame)
        self.origin = Pose2D(*c.initial_pose)
        self.goal = c.goal
        self.prior: OccupancyGrid | None = None
        if c.map is not None:
            path = FilePath(c.map)
            if not path.is_file():
                raise ConfigError(f"prior map {c.map!r} does not exist", source=self.instance_id, key_path="map")
            self.prior = load_map(path)
        self.path_clearance = c.path_clearance if c.path_clearance is not None else robot.width / 2 + 0.1
        self.side_corridor = c.side_corridor if c.side_corridor is not None else robot.width / 2 + 0.05
        self.layer = ObstacleLayer(
            resolution=c.layer_resolution, size_m=c.layer_size, persistence_s=c.layer_persistence_s,
            hold_s=math.inf if c.layer_hold_s is None else c.layer_hold_s, unseen_hold_s=c.layer_unseen_hold_s,
        )
        self.guard = SafetyGuard(
            length=robot.length,
            width=robot.width,
            limits=self.limits,
            margin=c.stop_margin,
            degraded_timeout_s=c.degraded_timeout_s,
            front_margin=c.stop_distance,
        )
        self._reset_mission()

    def _reset_mission(self) -> None:
        self.global_path: Path | None = None
        self.global_cursor: PathCursor | None = None
        self.plan_result: PlanResult | None = None
        self.static: StaticMask | None = None
        self._static_frame = Pose2D()  # pose of the static grid's frame in the planning frame
        self._side_source: tuple[OccupancyGrid, PathCursor] | None = None  # what the side mask was built from
        self._side_mask: StaticMask | None = None
        self._side_path: cKDTree | None = None  # the global path's points, for the corridor tests
        self.pose: Pose2D | None = None
        self.start_stamp: float | None = None
        self.finish_stamp: float | None = None
        self.stamp = 0.0
        self.finished = False
        self.success = False
        self.failure: str | None = None
        self.mode = "idle"
        self.travelled = 0.0
        self.tracking_errors: list[float] = []
        self.deviations: list[float] = []
        self.local_planner_calls = 0
        self.local_planner_cycles = 0
        self.local_planner_failures = 0
        self.replans = 0
        self.plan_failures = 0
        self._next_plan_at = -math.inf
        self.plan_goal: tuple[float, float] | None = None  # where the global path ends (planning frame)
        self.goal_substituted = False  # the goal was occupied: the path ends at the nearest free cell
        self.plans = 0  # global plans found
        self.goal_replans = 0
        self._next_goal_check = -math.inf
        self._approach: Path | None = None  # the straight last leg from a substitute to the occupied goal
        self._goal_lost = False  # the goal check found the path's end occupied and no way to a free cell
        self.guard_vetoes = 0  # DWA picks the guard would have stopped, replaced by the next best one
        self.detour_replans = 0
        self.detours_cut_short = 0  # detours left before their local goal: the path ahead was free again
        self.episodes = 0
        self.episode_until_s: float | None = None
        self.blockage: Blockage | None = None
        self.local_path: Path | None = None
        self.last_stop_reason: str | None = None
        self._progress_mark = (0.0, -math.inf)  # (arc length, stamp) of the last real progress
        self.obstacles = np.zeros((0, 2))
        self.new_near = np.zeros((0, 2))
        self.tracking_now = False  # this cycle counts for the tracking error (not in a detour)
        self._guard_since: float | None = None
        self._see_through_stamp = math.nan
        self.blocked_by: dict[str, Any] | None = None  # what ended the mission when it was an overhead obstacle

    def on_activate(self) -> None:
        self._peers = False
        if self.goal is not None:  # a mission: its peers must exist now, not at the first cycle
            self._resolve_peers()

    def _resolve_peers(self) -> None:
        if self._peers:
            return
        self.tracker_ctl = self.context.instance(self.config.tracker, Controller)
        self.local = self.context.instance(self.config.local_planner, Controller)
        self.planner = self.context.instance(self.config.planner, Planner)
        self.slam = self.context.instance(self.config.slam, Slam) if self.config.slam else None
        if self.prior is None and self.slam is None:
            raise ConfigError("needs a prior map (map) or a SLAM instance (slam)", source=self.instance_id)
        self._peers = True

    def sensor_mount(self, frame_id: str) -> Pose2D:
        """Where a scan's frame sits on the robot: fused scans are in ``base_link``, raw ones in the LIDAR's."""
        return Pose2D() if frame_id.startswith("base_link") else self.lidar

    def depth_slots(self, scan: LaserScan) -> np.ndarray | None:
        """Which slots of ``scan`` the depth camera filled, when ``scan`` is the fusion stage's latest output."""
        return camera_view(self.context.instances.get(self.config.scan_fusion or ""), scan)[0]

    def camera_blind(self) -> float:
        """The depth camera's blind range (see ``pseudo_laser``), m."""
        stage = self.context.instances.get(self.config.pseudo_laser or "")
        blind = getattr(stage, "blind_range_m", None)
        return float(blind) if isinstance(blind, int | float) else self.config.camera_blind_m

    def update_layer(self, pose: Pose2D, scan: LaserScan) -> None:
        """Fuse ``scan`` (seen from the robot at ``pose``) into the obstacle layer, with the depth camera's
        slots held and its view clearing held cells beyond its blind range (obstacle_layer docstring)."""
        sensor = pose.compose(self.sensor_mount(scan.header.frame_id))
        stage = self.context.instances.get(self.config.scan_fusion or "")
        held, see_through = camera_view(stage, scan, self.context.instances.get(self.config.pseudo_laser or ""))
        if see_through is not None:
            stamp = float(getattr(getattr(stage, "pseudo", None), "header", Header(math.nan, "")).stamp)
            if stamp == self._see_through_stamp:
                see_through = None  # that depth frame has cleared its cells already
            else:
                self._see_through_stamp = stamp
        fov = getattr(self.context.instances.get(self.config.pseudo_laser or ""), "fov_half_rad", None)
        self.layer.update(
            sensor, scan, held=held, held_origin=self.camera if held is not None else None,
            held_blind=self.camera_blind(), see_through=see_through,
            held_fov=float(fov) if isinstance(fov, int | float) else None,
        )

    def set_goal(self, x: float, y: float) -> None:
        """A new mission: forget the last one's path and statistics."""
        self.goal = (float(x), float(y))
        self._reset_mission()

    # ------------------------------------------------------------------ the cycle

    def step(self, inputs: ControlInput) -> VelocityCommand:
        t = inputs.stamp
        self.stamp = t
        pose = self.origin.compose(inputs.pose)
        if self.pose is not None:
            self.travelled += pose.distance_to(self.pose)
        self.pose = pose
        if inputs.scan is not None:
            self.update_layer(pose, inputs.scan)
        self.layer.clear_footprint(pose, self.robot.length / 2, self.robot.width / 2)
        stop = VelocityCommand(t, 0.0, 0.0)
        if self.finished or self.goal is None:
            self.mode = "done" if self.finished else "idle"
            self._end_run(t)
            return stop
        self._resolve_peers()
        if self.start_stamp is None:
            self.start_stamp = t
            self._progress_mark = (0.0, t)
        if self.global_path is None and not self._plan(pose, t):
            return stop
        assert self.global_cursor is not None
        if math.hypot(self.goal[0] - pose.x, self.goal[1] - pose.y) < self.config.goal_tolerance:
            self._finish(t, success=True)
            return stop
        self.obstacles = self.layer.occupied_points((pose.x, pose.y), self.config.obstacle_range)
        # the guard keeps stop_distance from these: new obstacles, and what only the depth camera sees (the
        # SLAM map may hold it, from the fused scans it registers, and the path takes no margin from it)
        held = self.layer.occupied_points((pose.x, pose.y), self.config.obstacle_range, held_only=True)
        self.new_near = np.vstack((self.new_obstacles(self.obstacles), held))
        arrived = self._approach is None and self._at_substitute(pose, inputs.velocity)
        if self._goal_lost or (arrived and not self._goal_ahead(pose)):
            self._wait_for_goal(t)
            return stop
        approach = arrived or self._approach is not None
        if not approach:
            self._check_goal(pose, t)
            if self.finished or self.global_path is None or self.global_cursor is None:
                return stop
        proj = self.global_cursor.project(pose.x, pose.y)
        if not approach:
            self._watch_progress(proj.s, t, pose)
            if self.finished or self.global_path is None:
                return stop
        peer_inputs = ControlInput(t, pose, inputs.velocity, self.global_path, inputs.scan, self.obstacles)
        # the last centimetres to a goal beside an obstacle go up to stop_margin of it, not stop_distance
        self.guard.front_margin = 0.0 if approach else self.config.stop_distance
        command = self._approach_goal(peer_inputs) if approach else self.navigate(peer_inputs, proj.s)
        if self.finished:
            return stop
        command = self.limits.clamp(command)
        degraded = bool(self.slam.degraded()) if self.slam is not None else False
        command, reason = self.guard.filter(t, pose, command, self.obstacles, degraded=degraded, ahead=self.new_near)
        self.last_stop_reason = reason
        if reason == "imminent collision":
            self._guard_since = t if self._guard_since is None else self._guard_since
        else:
            self._guard_since = None
        deviation = abs(proj.cross_track)
        self.deviations.append(deviation)
        self.tracking_now = not self.in_episode(proj.s)
        if self.tracking_now:
            self.tracking_errors.append(deviation)
        if self.config.publish:
            self._publish_local()
        return command

    def guard_blocked(self, t: float) -> bool:
        """True when the safety guard has held the robot for ``guard_detour_s``."""
        return self._guard_since is not None and t - self._guard_since >= self.config.guard_detour_s

    @abc.abstractmethod
    def navigate(self, inputs: ControlInput, s: float) -> VelocityCommand:
        """The policy's command for this cycle; ``inputs`` is in the planning frame with the global path,
        ``s`` the robot's arc length along the global path."""

    # ------------------------------------------------------------------ global planning

    def static_grid(self) -> tuple[OccupancyGrid, Pose2D]:
        """The map to plan on and the pose of its frame in the planning frame."""
        if self.prior is not None:
            return self.prior, Pose2D()
        assert self.slam is not None
        grid = self.slam.map()
        if self.goal is not None:  # the goal may lie beyond what SLAM has mapped: plan through unknown cells
            goal = self.origin.inverse().compose(Pose2D(self.goal[0], self.goal[1], 0.0))
            grid = pad_to_include(grid, goal.x, goal.y, margin=1.5)
        return grid, self.origin

    def _plan(
        self, pose: Pose2D, t: float, *, with_obstacles: bool = False, substitute: bool = True, counted: bool = True
    ) -> bool:
        """Plan the global path from ``pose`` to the goal; an occupied goal (``substitute``) gives way to the
        nearest free cell within ``goal_search_radius``. A failure is retried after ``plan_retry_s`` and,
        ``counted``, counts: ``max_plan_failures`` of them end the mission. The last path stays on failure."""
        if counted and t < self._next_plan_at:
            return False
        assert self.goal is not None
        grid, frame = self.static_grid()
        if self.plans > 0:
            grid = self._clear_seen_free(grid, frame)
        if with_obstacles:
            grid = self._burn_obstacles(grid, frame)
        start = frame.inverse().compose(pose)
        goal = frame.inverse().compose(Pose2D(self.goal[0], self.goal[1], pose.yaw))
        self.mode = "planning"
        radius = self.config.goal_search_radius if substitute else 0.0
        result, target = self._plan_with_clearance(grid, start, goal, goal_radius=radius)
        self.plan_result = result
        if not result.found or result.path is None or len(result.path) == 0:
            if not counted:
                return False
            self.plan_failures += 1
            self.failure = self._blocked_failure(f"global planning failed: {result.reason or 'no path'}")
            self._next_plan_at = t + self.config.plan_retry_s
            if self.plan_failures >= self.config.max_plan_failures:
                self._finish(t, success=False)
            return False
        self.plans += 1
        self._next_goal_check = t + self.config.goal_check_s
        end = frame.compose(target)
        self.plan_goal = (end.x, end.y)
        self.goal_substituted = target.distance_to(goal) > 1e-9
        self._approach = None
        self._goal_lost = False
        pts = result.path.points
        if frame != Pose2D():
            pts = to_parent(pts, frame)
        pts = np.vstack(([pose.x, pose.y], pts[1:])) if len(pts) > 1 else np.vstack(([pose.x, pose.y], pts))
        self.global_path = Path(Header(t, "map"), pts)
        self.global_cursor = PathCursor(densify(pts, PATH_SPACING), search_ahead_m=1.0)
        self.global_cursor.project(pose.x, pose.y, global_search=True)
        self.static = StaticMask(grid, margin=self.config.static_margin)
        self._static_frame = frame
        self.failure = None
        self.blockage = None
        self.episode_until_s = None
        self._progress_mark = (self.global_cursor.progress, t)
        self.on_new_path(self.global_path, t)
        if self.config.publish:
            self.context.publish(f"{self.instance_id}/global", self.global_path)
        return True

    def _plan_with_clearance(
        self, grid: OccupancyGrid, start: Pose2D, goal: Pose2D, *, goal_radius: float = 0.0
    ) -> tuple[PlanResult, Pose2D]:
        """:meth:`_plan_on` on ``grid`` with its occupied cells grown by ``clearance_m`` (to the goal itself,
        no substitute) and on ``grid`` itself: the grown map's path where it found one no more than
        ``clearance_detour_m`` longer than the other, else the path on ``grid``."""
        plain, plain_target = self._plan_on(grid, start, goal, goal_radius=goal_radius)
        grown = grow_obstacles(grid, self.config.clearance_m)
        if grown is grid:
            return plain, plain_target
        result, target = self._plan_on(grown, start, goal)
        if not (result.found and result.path is not None and len(result.path) > 0):
            return plain, plain_target
        found_plain = plain.found and plain.path is not None and len(plain.path) > 0
        if found_plain and plain.path is not None and result.path.length > plain.path.length + self.config.clearance_detour_m:
            return plain, plain_target
        return result, target

    def _plan_on(
        self, grid: OccupancyGrid, start: Pose2D, goal: Pose2D, *, goal_radius: float = 0.0
    ) -> tuple[PlanResult, Pose2D]:
        """The planner's answer and the goal it planned to.

        A start inside an obstacle's inflation (the robot stopped beside it) is retried once with the
        cells under the robot's body cleared: the body is there, nothing else is. A goal inside an
        obstacle's inflation is, with ``goal_radius`` > 0, replaced once by the nearest free cell within
        that radius (:meth:`nearest_free_goal`), as Nav2's planners do with their goal tolerance."""
        start_cleared = False
        for _ in range(3):
            try:
                return self.planner.plan(grid, start, goal), goal
            except StartOccupied as exc:
                if start_cleared:
                    return PlanResult(found=False, reason=f"{type(exc).__name__}: {exc}"), goal
                grid = clear_disc(grid, start.x, start.y, self.robot.width / 2 + 0.1)
                start_cleared = True
            except GoalOccupied as exc:
                free = self.nearest_free_goal(grid, goal, goal_radius) if goal_radius > 0 else None
                if free is None:
                    extra = f"; no free cell within {goal_radius:.2f} m of it" if goal_radius > 0 else ""
                    return PlanResult(found=False, reason=f"{type(exc).__name__}: {exc}{extra}"), goal
                goal, goal_radius = free, 0.0
            except PlanningError as exc:
                return PlanResult(found=False, reason=f"{type(exc).__name__}: {exc}"), goal
        return PlanResult(found=False, reason="planning gave up: start and goal both occupied"), goal

    def blocked_cells(self, grid: OccupancyGrid) -> np.ndarray:
        """The cells the global planner refuses for the robot's centre (its costmap's lethal and inscribed
        cells), or, for a planner without a costmap, the occupied cells grown by the robot's half width."""
        costmap = getattr(self.planner, "costmap", None)
        if callable(costmap):
            return np.asarray(costmap(grid).blocked, dtype=bool)
        from scipy.ndimage import distance_transform_edt

        occupied = grid.occupied_mask()
        if not occupied.any():
            return occupied
        return np.asarray(distance_transform_edt(~occupied) * grid.resolution <= self.robot.width / 2)

    def goal_blocked(self, grid: OccupancyGrid, goal: Pose2D) -> bool | None:
        """Whether the planner would refuse ``goal`` (grid frame) on ``grid``; None when it lies outside."""
        row, col = grid.world_to_cell(goal.x, goal.y)
        if not grid.in_bounds(row, col):
            return None
        return bool(self.blocked_cells(grid)[row, col])

    def nearest_free_goal(self, grid: OccupancyGrid, goal: Pose2D, radius: float) -> Pose2D | None:
        """The free cell nearest ``goal`` (grid frame) within ``radius``: cells the map has seen free before
        unknown ones (an unknown cell beyond a wall is no substitute for a goal inside the trench)."""
        res = grid.resolution
        row, col = grid.world_to_cell(goal.x, goal.y)
        reach = math.ceil(radius / res)
        r0, r1 = max(0, row - reach), min(grid.height, row + reach + 1)
        c0, c1 = max(0, col - reach), min(grid.width, col + reach + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        free = ~self.blocked_cells(grid)[r0:r1, c0:c1]
        rows, cols = np.mgrid[r0:r1, c0:c1]
        xs = grid.origin.x + (cols + 0.5) * res
        ys = grid.origin.y + (rows + 0.5) * res
        dist = np.hypot(xs - goal.x, ys - goal.y)
        ok = free & (dist <= radius + 1e-9)
        if not ok.any():
            return None
        unknown = grid.data[r0:r1, c0:c1] < 0
        rank = np.where(ok, dist + np.where(unknown, 2.0 * radius + 1.0, 0.0), np.inf)
        k = int(np.argmin(rank))
        i, j = np.unravel_index(k, rank.shape)
        return Pose2D(float(xs[i, j]), float(ys[i, j]), goal.yaw)

    def local_reference(self, start: Pose2D, goal: tuple[float, float]) -> FloatArray | None:
        """A path from ``start`` around what the obstacle layer sees to ``goal`` (the global planner on the
        layer's window), or None when there is none or it is no detour but a long way round
        (``detour_max_ratio``).

        The layer's cells: occupied, seen free, or never seen; a never-seen cell takes the static map's
        word (occupied there: blocked, otherwise free). Without it the window's unseen cells outside the
        trench walls were free, and with the trench blocked for a moment (a box crossing it) the
        reference went back out through a gap in the seen wall and round behind it."""
        grid = self.layer.to_occupancy_grid()
        data = grid.data.copy()
        unknown = data < 0
        data[unknown] = 0
        if unknown.any():
            rows, cols = np.nonzero(unknown)
            pts = grid.cell_centres(rows, cols)
            static = self._static_occupied(pts)
            data[rows[static], cols[static]] = 100
        local = OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id, stamp=grid.stamp)
        result, _ = self._plan_on(local, start, Pose2D(goal[0], goal[1], start.yaw))
        if not result.found or result.path is None or len(result.path) < 2:
            return None
        pts = result.path.points
        length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        direct = math.hypot(goal[0] - start.x, goal[1] - start.y)
        if length > self.config.detour_max_ratio * direct + self.robot.length:
            return None
        return pts

    def _static_occupied(self, points: FloatArray) -> np.ndarray:
        """Which planning-frame points fall in an occupied cell of the current static map (False outside it)."""
        grid, frame = self.static_grid()
        if frame != Pose2D():
            points = to_body(points, frame)
        col = np.floor((points[:, 0] - grid.origin.x) / grid.resolution).astype(np.int64)
        row = np.floor((points[:, 1] - grid.origin.y) / grid.resolution).astype(np.int64)
        inside = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
        out = np.zeros(len(points), dtype=bool)
        out[inside] = grid.occupied_mask()[row[inside], col[inside]]
        return out

    def on_new_path(self, path: Path, t: float) -> None:
        """Called when a global path is (re)planned."""

    def _clear_seen_free(self, grid: OccupancyGrid, frame: Pose2D) -> OccupancyGrid:
        """The grid with its occupied cells freed where the obstacle layer has seen free space all round
        (the cell and its eight neighbours: a wall the beams end at is never cleared) and the depth camera
        never saw anything (the LIDAR passes under a bracket arm: its cells look free to it). A SLAM map
        keeps a moving obstacle's trail for a while (a box that crossed the trench is a wall across it);
        a replan must not take that for the trench being closed and go round behind the walls."""
        layer = self.layer
        seen_free = (layer.logodds < 0) & ~np.isfinite(layer.held_hit)  # never seen by the depth camera
        if not seen_free.any():
            return grid
        from scipy.ndimage import binary_erosion

        seen_free = binary_erosion(seen_free, structure=np.ones((3, 3), dtype=bool), border_value=False)
        rows, cols = np.nonzero(grid.occupied_mask())
        if len(rows) == 0:
            return grid
        px, py = to_parent(grid.cell_centres(rows, cols), frame).T
        lc = np.floor(px / layer.resolution).astype(np.int64) - layer.origin[0]
        lr = np.floor(py / layer.resolution).astype(np.int64) - layer.origin[1]
        inside = (lr >= 0) & (lr < layer.cells) & (lc >= 0) & (lc < layer.cells)
        clear = np.zeros(len(rows), dtype=bool)
        clear[inside] = seen_free[lr[inside], lc[inside]]
        if not clear.any():
            return grid
        data = grid.data.copy()
        data[rows[clear], cols[clear]] = 0
        return OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id, stamp=grid.stamp)

    def _burn_obstacles(self, grid: OccupancyGrid, frame: Pose2D) -> OccupancyGrid:
        """The grid with the layer's new obstacles, and what only the depth camera sees (the grid may hold
        it in part, from the fused scans SLAM registers), marked occupied (for a replan around them)."""
        new = np.vstack((self.new_obstacles(self.layer.occupied_points()), self.layer.occupied_points(held_only=True)))
        data = grid.data.copy()
        if len(new):
            local = to_body(new, frame)
            cols = np.floor((local[:, 0] - grid.origin.x) / grid.resolution).astype(np.int64)
            rows = np.floor((local[:, 1] - grid.origin.y) / grid.resolution).astype(np.int64)
            ok = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
            data[rows[ok], cols[ok]] = 100
        return OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id, stamp=grid.stamp)

    # ------------------------------------------------------------------ the goal

    def _at_substitute(self, pose: Pose2D, velocity: VelocityCommand) -> bool:
        """At the end of a path that ends short of an occupied goal: within ``goal_tolerance`` of it and
        stopped there (or within 5 cm)."""
        if not self.goal_substituted or self.plan_goal is None:
            return False
        d = math.hypot(self.plan_goal[0] - pose.x, self.plan_goal[1] - pose.y)
        stopped = abs(velocity.linear) < 1e-3 and abs(velocity.angular) < 1e-3
        return d < self.config.goal_tolerance and (stopped or d < 0.05)

    def _goal_ahead(self, pose: Pose2D) -> bool:
        """The goal lies within ``goal_search_radius`` and within 60 degrees of the heading: a last leg
        straight on, not a turn on the spot beside whatever occupies the goal."""
        assert self.goal is not None
        dx, dy = self.goal[0] - pose.x, self.goal[1] - pose.y
        if math.hypot(dx, dy) > max(self.config.goal_search_radius, self.config.goal_tolerance):
            return False
        bearing = math.atan2(dy, dx) - pose.yaw
        return abs(math.atan2(math.sin(bearing), math.cos(bearing))) <= math.radians(60.0)

    def _wait_for_goal(self, t: float) -> None:
        """At the nearest free cell of an occupied goal that is no straight leg away, or short of an
        occupied goal with no way to a free cell: hold still and replan every ``plan_retry_s`` (the goal
        itself at a substitute, else with substitution); each failure counts towards ``max_plan_failures``."""
        self.mode = "waiting for the goal"
        self._progress_mark = (self._progress_mark[0], t)
        assert self.pose is not None
        substitute = self._goal_lost
        if t >= self._next_plan_at and not self._plan(self.pose, t, substitute=substitute) and not self.finished:
            self.mode = "waiting for the goal"

    def _approach_goal(self, inputs: ControlInput) -> VelocityCommand:
        """From the nearest free cell of an occupied goal, the last centimetres: DWA on the straight segment
        to the goal itself, against the obstacle layer with the body's exact outline and the safety guard
        (the planner's inscribed radius is a margin for whole paths, wider than the body). Meanwhile the
        goal itself is replanned every ``plan_retry_s`` (what occupies it on the map may have gone); each
        failed plan counts towards ``max_plan_failures``, so a goal that stays out of reach ends the mission."""
        assert self.goal is not None
        t, pose = inputs.stamp, inputs.pose
        if self._approach is None:
            pts = densify(np.array([[pose.x, pose.y], [self.goal[0], self.goal[1]]]), PATH_SPACING)
            self._approach = Path(Header(t, "map"), pts)
            self.local.reset()
            self.local_planner_calls += 1
        self.mode = "approaching the goal"
        self._progress_mark = (self._progress_mark[0], t)
        if t >= self._next_plan_at and self._plan(inputs.pose, t, substitute=False):
            return self.navigate(
                ControlInput(t, pose, inputs.velocity, self.global_path, inputs.scan, inputs.obstacles),
                self.global_cursor.project(pose.x, pose.y).s if self.global_cursor is not None else 0.0,
            )
        if self.finished:
            return VelocityCommand(t, 0.0, 0.0)
        return self.run_local_planner(inputs, self._approach)

    def _check_goal(self, pose: Pose2D, t: float) -> None:
        """Within ``goal_check_range`` of the path's end, every ``goal_check_s``: replan when the latest map
        has the goal occupied while the path leads to it (the map the path was planned on may not have
        covered it yet), has the substitute occupied, or has a substituted goal free again. A failed
        replan keeps the last path and counts nothing."""
        c = self.config
        if t < self._next_goal_check or self.goal is None or self.goal_replans >= c.max_goal_replans:
            return
        end_xy = self.plan_goal if self.plan_goal is not None else self.goal
        if math.hypot(end_xy[0] - pose.x, end_xy[1] - pose.y) > c.goal_check_range:
            return
        self._next_goal_check = t + c.goal_check_s
        grid, frame = self.static_grid()
        grid = self._clear_seen_free(grid, frame)  # as a replan would see it
        goal = frame.inverse().compose(Pose2D(self.goal[0], self.goal[1], 0.0))
        blocked = self.goal_blocked(grid, goal)
        if blocked is None:
            return
        if self.goal_substituted and self.plan_goal is not None:
            end = frame.inverse().compose(Pose2D(self.plan_goal[0], self.plan_goal[1], 0.0))
            replan = not blocked or bool(self.goal_blocked(grid, end))
        else:
            replan = blocked
        if not replan:
            return
        if self._plan(pose, t, counted=False):
            self.goal_replans += 1
        elif blocked:
            # the path ends in something and there is no way to a free cell near it: driving on would
            # drive into it; hold still and retry as at a substitute (counted, so the mission ends)
            self._goal_lost = True

    def _watch_progress(self, s: float, t: float, pose: Pose2D) -> None:
        """Replan (with the new obstacles in the map) when the robot made no progress for a while."""
        mark_s, mark_t = self._progress_mark
        if s > mark_s + 0.1:
            self._progress_mark = (s, t)
            return
        if t - mark_t < self.config.stuck_timeout_s:
            return
        if self.replans >= self.config.max_replans:
            self.failure = self._blocked_failure(f"no progress for {t - mark_t:.1f} s after {self.replans} replans")
            self._finish(t, success=False)
            return
        self.replans += 1
        self.global_path = None
        if not self._plan(pose, t, with_obstacles=True):
            self._progress_mark = (mark_s, t)  # try again later

    def _finish(self, t: float, *, success: bool) -> None:
        self.finished = True
        self.success = success
        self.finish_stamp = t
        self.mode = "done"
        self._end_run(t)

    def _end_run(self, t: float) -> None:
        """With ``end_run``: once the mission has been over ``end_run_after_s``, ask the runtime to end the run."""
        c = self.config
        if not (c.end_run and self.finished) or self.finish_stamp is None or t - self.finish_stamp < c.end_run_after_s - 1e-9:
            return
        outcome = "goal reached" if self.success else f"gave up: {self.failure or 'navigation failed'}"
        self.context.request_stop(f"{self.name} mission over ({outcome})")

    # ------------------------------------------------------------------ obstacles on the path

    def overhead_obstacle(self) -> FloatArray | None:
        """The nearest point (planning frame) of an obstacle only the depth camera sees (the layer's held
        cells: above or below the LIDAR plane) that lies within ``path_clearance`` of the global path
        between the robot and ``obstacle_lookahead`` + one robot length ahead; None when there is none."""
        cursor, pose = self.global_cursor, self.pose
        if cursor is None or pose is None:
            return None
        layer = self.layer
        rows, cols = np.nonzero(layer.occupied_mask() & np.isfinite(layer.held_hit))
        if len(rows) == 0:
            return None
        res = layer.resolution
        pts = np.column_stack(((cols + layer.origin[0] + 0.5) * res, (rows + layer.origin[1] + 0.5) * res))
        pts = self.new_obstacles(pts)
        if len(pts) == 0:
            return None
        s0 = cursor.project(pose.x, pose.y, update=False).s
        ahead = (cursor.s >= s0 - self.robot.length / 2) & (
            cursor.s <= s0 + self.config.obstacle_lookahead + self.robot.length
        )
        if not ahead.any():
            return None
        path_tree = cKDTree(cursor.points[ahead])
        dist, _ = path_tree.query(pts, distance_upper_bound=self.path_clearance)
        on_path = pts[np.isfinite(dist)]
        if len(on_path) == 0:
            return None
        nearest = on_path[int(np.argmin(np.hypot(on_path[:, 0] - pose.x, on_path[:, 1] - pose.y)))]
        # a LIDAR-seen new obstacle on the path as near (a box whose top edge the camera also sees) blocks first
        rows, cols = np.nonzero(layer.occupied_mask() & ~np.isfinite(layer.held_hit))
        if len(rows):
            other = np.column_stack(((cols + layer.origin[0] + 0.5) * res, (rows + layer.origin[1] + 0.5) * res))
            if len(other):
                d_other, _ = path_tree.query(other, distance_upper_bound=self.path_clearance)
                other = other[np.isfinite(d_other)]
                reach = math.hypot(nearest[0] - pose.x, nearest[1] - pose.y) + 2 * res
                if len(other) and float(np.hypot(other[:, 0] - pose.x, other[:, 1] - pose.y).min()) <= reach:
                    return None
        return nearest

    def _blocked_failure(self, failure: str) -> str:
        """``failure``, led by "blocked by an overhead obstacle at X m" (X: its planning-frame x, the
        position along a trench that runs along x) when such an obstacle lies on the path ahead; the
        obstacle is kept in ``blocked_by`` for the summary and the inspection mission."""
        point = self.overhead_obstacle()
        if point is None:
            self.blocked_by = None
            return failure
        x, y = float(point[0]), float(point[1])
        message = f"blocked by an overhead obstacle at {x:.2f} m"
        self.blocked_by = {"obstacle": "overhead", "at_m": round(x, 3), "x": round(x, 3), "y": round(y, 3),
                           "message": message}
        return f"{message} ({failure})"

    def new_obstacles(self, points: FloatArray) -> FloatArray:
        """The points (planning frame) that the static map does not explain."""
        if self.static is None or len(points) == 0:
            return points
        f = self._static_frame
        local = to_body(points, f) if f != Pose2D() else points
        new = ~self.static.is_static(local)
        if new.any() and self.prior is None and self.config.side_structure:
            # without a prior map the static frame is the SLAM map's, so ``local`` is in its frame too
            new[new] = ~self._side_structure(local[new], points[new])
        return points[new]

    def _side_structure(self, local: FloatArray, points: FloatArray) -> np.ndarray:
        """Which points (``local`` in the SLAM map's frame, ``points`` in the planning frame) the current
        SLAM map explains outside the global path's corridor.

        The path was planned on the SLAM map of its time, which did not reach far down the trench; the
        trays and walls seen since are not new obstacles. Only the SLAM map's occupied cells farther than
        ``side_corridor`` from the global path count (with ``static_margin`` round them): what is on the
        path stays new however long it has been mapped. After 20 m with the SLAM frame 0.1 m off
        sideways, the bracket ends along the tray (seen by the depth camera only, 0.1 m in front of
        the tray the LIDAR maps) read within ``path_clearance`` of the old path: a detour every metre.
        A point inside the corridor is never side structure, whatever lies within ``static_margin`` of
        it: a worker standing at the corridor's edge, mapped since, had its cells beyond the edge make
        its near face static, and the detours round it began and ended with single cells of that face
        (table 2, 30 m pair 0 repeat 1: five detours, then DWA stuck beside the worker for 14 s)."""
        assert self.slam is not None and self.global_cursor is not None
        grid = self.slam.map()
        src = self._side_source
        if src is None or src[0] is not grid or src[1] is not self.global_cursor:
            self._side_source = (grid, self.global_cursor)
            self._side_mask = None
            self._side_path = cKDTree(self.global_cursor.points)
            rows, cols = np.nonzero(grid.occupied_mask())
            if len(rows):
                cells = to_parent(grid.cell_centres(rows, cols), self.origin)  # the path is in the planning frame
                dist, _ = self._side_path.query(cells, distance_upper_bound=self.side_corridor)
                side = ~np.isfinite(dist)
                data = np.zeros_like(grid.data)
                data[rows[side], cols[side]] = 100
                side_grid = OccupancyGrid(grid.resolution, grid.origin, data, frame_id=grid.frame_id)
                self._side_mask = StaticMask(side_grid, margin=self.config.static_margin)
        if self._side_mask is None or self._side_path is None:
            return np.zeros(len(local), dtype=bool)
        side = self._side_mask.is_static(local)
        if side.any():
            inside, _ = self._side_path.query(points[side], distance_upper_bound=self.side_corridor)
            side[side] = ~np.isfinite(inside)
        return side

    def confirmed_new_obstacles(self, *, ignore_static: bool = False) -> FloatArray:
        """New obstacle cells seen often enough (``confirm_hits``), within the watch range.

        ``ignore_static``: every confirmed cell (for when the static map is known to be wrong)."""
        assert self.pose is not None
        mask = self.layer.occupied_mask() & (self.layer.logodds >= self.config.confirm_hits)
        rows, cols = np.nonzero(mask)
        res = self.layer.resolution
        pts = np.column_stack(((cols + self.layer.origin[0] + 0.5) * res, (rows + self.layer.origin[1] + 0.5) * res))
        reach = self.config.obstacle_lookahead + self.robot.length
        near = (pts[:, 0] - self.pose.x) ** 2 + (pts[:, 1] - self.pose.y) ** 2 <= reach * reach
        return pts[near] if ignore_static else self.new_obstacles(pts[near])

    def find_blockage(self, s: float, *, ignore_static: bool = False) -> Blockage | None:
        """A confirmed new obstacle within ``path_clearance`` of the global path in [s, s + lookahead]."""
        cursor = self.global_cursor
        assert cursor is not None
        new = self.confirmed_new_obstacles(ignore_static=ignore_static)
        if len(new) == 0:
            return None
        ahead = (cursor.s >= s) & (cursor.s <= s + self.config.obstacle_lookahead)
        if not ahead.any():
            return None
        path_tree = cKDTree(cursor.points[ahead])
        dist, _ = path_tree.query(new, distance_upper_bound=self.path_clearance)
        touching = np.isfinite(dist)
        if not touching.any():
            return None
        cluster = self._cluster(new, touching)
        # the paper: delete the path points within one robot length of the obstacle on the path. The
        # circle is centred on the cluster's points near the path, not on the tray or wall cells the
        # cluster links to beyond them: a worker beside a tray line took the whole visible tray with it,
        # and the local goal ran ahead of the robot as more of the tray was seen
        near_path, _ = path_tree.query(cluster, distance_upper_bound=self.path_clearance)
        tree = cKDTree(cluster[np.isfinite(near_path)])
        d_all, _ = tree.query(cursor.points, distance_upper_bound=self.robot.length)
        deleted = np.isfinite(d_all) & (cursor.s >= s)
        if not deleted.any():
            return None
        idx = np.nonzero(deleted)[0]
        first = int(idx[0])
        # the first point kept after the contiguous run of deleted points that starts at ``first``
        after = first
        while after < len(cursor.s) and deleted[after]:
            after += 1
        if after >= len(cursor.s):
            after = len(cursor.s) - 1
        goal = cursor.points[after]
        return Blockage(cluster, float(cursor.s[first]), float(cursor.s[after]), (float(goal[0]), float(goal[1])))

    def _cluster(self, points: FloatArray, seeds: np.ndarray) -> FloatArray:
        """The points connected (links <= cluster_link) to the seed points."""
        tree = cKDTree(points)
        member = seeds.copy()
        frontier = np.nonzero(seeds)[0]
        while len(frontier):
            nbrs = tree.query_ball_point(points[frontier], self.config.cluster_link)
            found = np.unique(np.concatenate([np.asarray(n, dtype=np.int64) for n in nbrs]))
            found = found[~member[found]]
            member[found] = True
            frontier = found
        return points[member]

    def begin_episode(self, blockage: Blockage) -> None:
        self.episodes += 1
        self.blockage = blockage
        self.episode_until_s = blockage.s_to

    def in_episode(self, s: float) -> bool:
        if self.episode_until_s is None:
            return False
        if s >= self.episode_until_s:
            self.episode_until_s = None
            self.blockage = None
            return False
        return True

    # ------------------------------------------------------------------ peers

    def run_local_planner(self, inputs: ControlInput, path: Path) -> VelocityCommand:
        """One DWA cycle towards ``path``'s last point; a stop when it finds no admissible trajectory.

        DWA's pick must also pass the safety guard: when the guard would stop it, the cheapest of DWA's
        admissible samples that the guard lets through is sent instead (a stop when there is none).
        The two check a body near an obstacle differently (DWA on a distance field with half a cell
        of tolerance, the guard on the points themselves); without this DWA proposed the same vetoed
        motion every cycle and the robot stood beside the obstacle until the mission gave up."""
        self.local_planner_cycles += 1
        local_inputs = ControlInput(inputs.stamp, inputs.pose, inputs.velocity, path, inputs.scan, inputs.obstacles)
        try:
            command = self.local.compute(local_inputs)
        except ControllerError:
            self.local_planner_failures += 1
            return VelocityCommand(inputs.stamp, 0.0, 0.0)
        obstacles = inputs.obstacles if inputs.obstacles is not None else np.zeros((0, 2))
        ahead = self.new_near if obstacles is self.obstacles else None
        if not self.guard.imminent_collision(inputs.pose, self.limits.clamp(command), obstacles, ahead=ahead):
            return command
        result = getattr(self.local, "last_result", None)
        cost = getattr(result, "cost", None)
        samples = getattr(result, "samples", None)
        if cost is None or samples is None:
            return command  # the guard stops it
        self.guard_vetoes += 1
        for i in np.argsort(cost, kind="stable"):
            if not math.isfinite(float(cost[i])):
                break
            candidate = VelocityCommand(inputs.stamp, float(samples[i, 0]), float(samples[i, 1]))
            if not self.guard.imminent_collision(inputs.pose, self.limits.clamp(candidate), obstacles, ahead=ahead):
                return candidate
        return VelocityCommand(inputs.stamp, 0.0, 0.0)

    # ------------------------------------------------------------------ diagnostics

    def _publish_local(self) -> None:
        if self.local_path is not None and self.local_path is not getattr(self, "_published_local", None):
            self.context.publish(f"{self.instance_id}/local", self.local_path)
            self._published_local = self.local_path
        result = getattr(self.local, "last_result", None)
        if result is None or result is getattr(self, "_published_result", None):
            return
        self._published_result = result
        header = Header(self.stamp, "map")
        n = self.config.publish_candidates
        if n > 0 and len(result.trajectories):
            picks = np.unique(np.linspace(0, len(result.trajectories) - 1, n).round().astype(int))
            for k, i in enumerate(picks):
                self.context.publish(f"{self.local.instance_id}/candidate/{k}", Path(header, result.trajectories[i, :, :2]))
        best = result.best_trajectory
        if best is not None:
            self.context.publish(f"{self.local.instance_id}/best", Path(header, best[:, :2]))

    # ------------------------------------------------------------------ statistics

    def elapsed(self) -> float:
        if self.start_stamp is None:
            return 0.0
        end = self.finish_stamp if self.finish_stamp is not None else self.stamp
        return end - self.start_stamp

    def stats(self) -> dict[str, Any]:
        errors = np.asarray(self.tracking_errors) if self.tracking_errors else np.zeros(0)
        deviations = np.asarray(self.deviations) if self.deviations else np.zeros(0)
        return {
            "fusion": self.name,
            "goal": list(self.goal) if self.goal is not None else None,
            "finished": self.finished,
            "success": self.success,
            "failure": self.failure,
            "time_s": round(self.elapsed(), 3),
            "path_length_m": round(self.travelled, 4),
            "global_path_length_m": round(self.global_path.length, 4) if self.global_path is not None else None,
            "tracking_error_m": round(float(errors.mean()), 4) if errors.size else None,
            "tracking_error_max_m": round(float(errors.max()), 4) if errors.size else None,
            "path_deviation_max_m": round(float(deviations.max()), 4) if deviations.size else None,
            "perceived_min_clearance_m": round(self.guard.min_clearance, 4)
            if math.isfinite(self.guard.min_clearance)
            else None,
            "local_planner_calls": self.local_planner_calls,
            "local_planner_cycles": self.local_planner_cycles,
            "local_planner_failures": self.local_planner_failures,
            "obstacle_episodes": self.episodes,
            "replans": self.replans,
            "plan_failures": self.plan_failures,
            "goal_replans": self.goal_replans,
            "goal_substituted": self.goal_substituted,
            "plan_goal": [round(v, 3) for v in self.plan_goal] if self.plan_goal is not None else None,
            "guard_vetoes": self.guard_vetoes,
            "detour_replans": self.detour_replans,
            "detours_cut_short": self.detours_cut_short,
            "collision_stops": self.guard.collision_stops,
            "pose_lost_stops": self.guard.pose_lost_stops,
            "blocked_by": dict(self.blocked_by) if self.blocked_by is not None else None,
        }

    def report(self) -> dict[str, Any]:
        """Top-level figures for ``summary.json`` (ground-truth figures come from the ``nav-monitor``)."""
        st = self.stats()
        if self.config.save_map and self.context.output_dir is not None and self.slam is not None:
            from trenchbot.core.mapio import save_map

            try:
                save_map(self.slam.map(), FilePath(self.context.output_dir) / "map.yaml")
            except (OSError, ValueError) as exc:
                st["map_error"] = str(exc)
        keys = (
            "success", "time_s", "path_length_m", "tracking_error_m", "tracking_error_max_m",
            "local_planner_calls", "replans", "fusion",
        )
        out = {key: st[key] for key in keys}
        if st["blocked_by"] is not None:
            out["blocked_by"] = st["blocked_by"]
        return out
