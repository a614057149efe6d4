"""The dynamic window approach (Fox, Burgard, Thrun 1997) on the crawler's kinematics.

Every control cycle:

1. the *dynamic window*: the (v, w) pairs reachable from the last command within one control
   period under the acceleration limits, clipped by the speed limits and by each track's speed
   limit, sampled on a ``linear_samples`` x ``angular_samples`` grid;
2. *rollouts*: each pair is held for ``predict_time`` seconds (closed-form arcs, all pairs at
   once as numpy arrays);
3. *collision checks*: points along the outline of the 0.50 x 0.30 m body, at every rollout step,
   look up a Euclidean distance field built once per cycle around the robot. A rollout is *admissible* when its first collision (clearance
   below ``safety_margin``) comes later than the time the base needs to stop plus a reaction time;
4. *cost*: heading (end heading vs the direction to a carrot point on the path), distance of the
   end point to the path, progress towards the carrot, clearance and speed; the cheapest
   admissible rollout's (v, w) is the command;
5. *clearance*: an admissible rollout whose body comes nearer than ``clearance_m`` (or than it is
   now, when that is less) to an obstacle point within the horizon pays ``CLEARANCE_PENALTY`` times
   the clearance it loses below that, over ``clearance_m``, so the robot passes an obstacle with
   ``clearance_m`` wherever the channel leaves room and, where it is already nearer (a narrow gap),
   loses no more. Not applied while escaping (the start pose already inside the margin).

Obstacles are ``ControlInput.obstacles`` (map-frame points, what the fusion policy's obstacle
layer holds) or, when absent, the latest scan moved to the map frame through the LIDAR mount.
The path is the local reference: its last point is the local goal. When no rollout is
admissible, :class:`~trenchbot.core.errors.NoValidTrajectory` is raised; the caller stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np
from pydantic import Field, model_validator
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree
from trenchbot.core.errors import ControllerError, NoValidTrajectory
from trenchbot.core.kinds import ControlInput, Controller
from trenchbot.core.messages import FloatArray, Pose2D, VelocityCommand
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.controllers.geometry import PathCursor, densify, mount_pose, scan_to_frame, to_body
from trenchbot.plugins.controllers.limits import MotionLimits
from trenchbot.plugins.controllers.safety import rectangle_distance

CLEARANCE_PENALTY = 100.0  # cost of a rollout that touches an obstacle point, scaled by the clearance it lacks


@dataclass(slots=True)
class DwaResult:
    """What one DWA cycle considered (for the recorder, tests and the fusion policy)."""

    samples: FloatArray  # (S, 2) v, w
    trajectories: FloatArray  # (S, n, 3) x, y, yaw
    clearance: FloatArray  # (S,) minimum clearance over the horizon (m, capped)
    admissible: np.ndarray  # (S,) bool
    cost: FloatArray  # (S,) inf where inadmissible
    best: int  # index of the chosen sample, -1 when none
    carrot: tuple[float, float]
    escape: bool  # the start pose itself was within the safety margin

    @property
    def best_trajectory(self) -> FloatArray | None:
        return None if self.best < 0 else self.trajectories[self.best]


def footprint_perimeter(length: float, width: float, spacing: float) -> FloatArray:
    """(P, 2) points every ~``spacing`` along the body rectangle's outline, in ``base_link``.

    The clearance of the body is the smallest obstacle distance of these points (exact to half a
    spacing for obstacles outside the body), unlike a chain of circles, which overstates the
    body's reach at its front and back by tens of centimetres.
    """
    hl, hw = length / 2, width / 2
    nx = max(2, math.ceil(length / spacing) + 1)
    ny = max(2, math.ceil(width / spacing) + 1)
    xs = np.linspace(-hl, hl, nx)
    ys = np.linspace(-hw, hw, ny)[1:-1]
    outline = [
        np.column_stack((xs, np.full(nx, hw))),
        np.column_stack((xs, np.full(nx, -hw))),
        np.column_stack((np.full(len(ys), hl), ys)),
        np.column_stack((np.full(len(ys), -hl), ys)),
    ]
    return np.vstack(outline)


def rollout(x: float, y: float, yaw: float, v: FloatArray, w: FloatArray, times: FloatArray) -> FloatArray:
    """Constant-(v, w) arcs from one pose: (S, n, 3) for S samples and n time steps (closed form)."""
    v = v[:, None]
    w = w[:, None]
    t = times[None, :]
    theta = yaw + w * t
    straight = np.abs(w) < 1e-6
    safe_w = np.where(straight, 1.0, w)
    xs = np.where(straight, x + v * t * math.cos(yaw), x + v / safe_w * (np.sin(theta) - math.sin(yaw)))
    ys = np.where(straight, y + v * t * math.sin(yaw), y - v / safe_w * (np.cos(theta) - math.cos(yaw)))
    return np.stack((xs, ys, theta), axis=-1)


@numba.njit(cache=True, fastmath=True)
def _outline_clearance(
    traj: FloatArray, outline: FloatArray, field: FloatArray, x0: float, y0: float, res: float, cap: float
) -> FloatArray:  # pragma: no cover - compiled
    """Smallest field value under the body outline at every rollout step: (S, n)."""
    n_s, n_t = traj.shape[0], traj.shape[1]
    cells = field.shape[0]
    out = np.empty((n_s, n_t))
    for i in range(n_s):
        for j in range(n_t):
            x, y, yaw = traj[i, j, 0], traj[i, j, 1], traj[i, j, 2]
            c, s = math.cos(yaw), math.sin(yaw)
            best = cap
            for k in range(outline.shape[0]):
                px = x + c * outline[k, 0] - s * outline[k, 1]
                py = y + s * outline[k, 0] + c * outline[k, 1]
                col = int(math.floor((px - x0) / res))  # noqa: RUF046 - numba
                row = int(math.floor((py - y0) / res))  # noqa: RUF046 - numba
                if 0 <= col < cells and 0 <= row < cells:
                    value = field[row, col]
                    if value < best:
                        best = value
            out[i, j] = best
    return out


class DistanceField:
    """Euclidean distance to the nearest obstacle point on a small grid around the robot.

    Built once per cycle (one ``distance_transform_edt`` of a few hundred cells a side); every
    footprint-circle query is then an array lookup. Distances are exact to within half a cell.
    """

    def __init__(
        self,
        obstacles: FloatArray,
        centre: tuple[float, float],
        half_size: float,
        resolution: float,
        cap: float,
        *,
        point_radius: float = 0.0,
    ) -> None:
        self.resolution = resolution
        self.cells = max(4, math.ceil(2 * half_size / resolution))
        self.x0 = centre[0] - self.cells * resolution / 2
        self.y0 = centre[1] - self.cells * resolution / 2
        self.cap = cap
        occupied = np.zeros((self.cells, self.cells), dtype=bool)
        if len(obstacles):
            col = np.floor((obstacles[:, 0] - self.x0) / resolution).astype(np.int64)
            row = np.floor((obstacles[:, 1] - self.y0) / resolution).astype(np.int64)
            ok = (col >= 0) & (col < self.cells) & (row >= 0) & (row < self.cells)
            occupied[row[ok], col[ok]] = True
        if occupied.any():
            self.field = distance_transform_edt(~occupied) * resolution - point_radius
        else:
            self.field = np.full((self.cells, self.cells), cap)
        self.field = np.ascontiguousarray(np.minimum(self.field, cap), dtype=np.float64)

    def along(self, traj: FloatArray, outline: FloatArray) -> FloatArray:
        """Clearance of the body outline at every pose of (S, n, 3) rollouts: (S, n)."""
        return _outline_clearance(
            np.ascontiguousarray(traj), outline, self.field, self.x0, self.y0, self.resolution, self.cap
        )

    def __call__(self, x: FloatArray, y: FloatArray) -> FloatArray:
        col = np.floor((x - self.x0) / self.resolution).astype(np.int64)
        row = np.floor((y - self.y0) / self.resolution).astype(np.int64)
        ok = (col >= 0) & (col < self.cells) & (row >= 0) & (row < self.cells)
        out = np.full(x.shape, self.cap)
        out[ok] = self.field[row[ok], col[ok]]
        return out


class DwaController(Controller):
    """Dynamic window approach: sampled (v, w) rollouts scored on heading, path, progress, clearance, speed."""

    name: ClassVar[str] = "dwa"

    class Config(PluginConfig):
        predict_time: float = Field(2.0, gt=0, description="rollout horizon, s")
        sim_dt: float = Field(0.1, gt=0, description="rollout time step, s")
        control_dt: float = Field(0.1, gt=0, description="control period: the window's half width is accel * dt")
        linear_samples: int = Field(11, ge=2)
        angular_samples: int = Field(21, ge=3)
        max_linear: float | None = Field(None, gt=0, description="m/s; default the robot's cruise speed")
        max_angular: float | None = Field(None, gt=0, description="rad/s; default the robot's max angular speed")
        min_linear: float = Field(0.0, description="m/s; 0 forbids reversing")
        footprint_spacing: float = Field(0.06, gt=0, description="spacing of the outline points checked, m")
        safety_margin: float = Field(0.02, ge=0, description="clearance below this counts as a collision, m")
        clearance_m: float = Field(
            0.0, ge=0, description="rollouts that come nearer than this to an obstacle within the horizon rank after "
            "every admissible one that keeps it (taken only where the channel leaves no room for it); 0: off, m",
        )
        clearance_cap: float = Field(0.4, gt=0, description="clearance beyond this costs nothing, m")
        reaction_time: float = Field(0.3, ge=0, description="added to the stopping time for admissibility, s")
        obstacle_range: float = Field(3.0, gt=0, description="obstacles farther than this are ignored, m")
        carrot_distance: float = Field(1.0, gt=0, description="heading target: this far along the path, m")
        path_scale: float = Field(0.3, gt=0, description="path distance that costs 1, m")
        heading_weight: float = Field(0.6, ge=0)
        path_weight: float = Field(1.0, ge=0)
        progress_weight: float = Field(1.0, ge=0)
        clearance_weight: float = Field(0.8, ge=0)
        collision_weight: float = Field(1.0, ge=0, description="weight of the free run before a collision")
        ray_length: float = Field(1.0, ge=0, description="the free run continues this far along the end heading, m")
        speed_weight: float = Field(0.4, ge=0)
        goal_tolerance: float = Field(0.1, gt=0, description="closer than this to the local goal: stop, m")
        field_resolution: float = Field(0.025, gt=0, description="cell size of the distance field, m")
        point_radius: float = Field(
            0.025, ge=0, description="each obstacle point is a disc this big (closes the gaps between grid cells), m"
        )

        @model_validator(mode="after")
        def _steps(self) -> DwaController.Config:
            if self.sim_dt > self.predict_time:
                raise ValueError("sim_dt must not exceed predict_time")
            return self

    config: Config

    def on_configure(self) -> None:
        c = self.config
        robot = self.context.robot
        self.limits = MotionLimits.from_robot(
            robot, max_linear=c.max_linear, max_angular=c.max_angular, min_linear=c.min_linear
        )
        self.outline = footprint_perimeter(robot.length, robot.width, c.footprint_spacing)
        self.half_length, self.half_width = robot.length / 2, robot.width / 2
        self.times = np.arange(1, round(c.predict_time / c.sim_dt) + 1) * c.sim_dt
        self.lidar = mount_pose(robot.mount("lidar"))
        self.last_result: DwaResult | None = None
        self.cycles = 0
        self._path_key: int | None = None
        self._cursor: PathCursor | None = None

    def reset(self) -> None:
        self._path_key = None
        self._cursor = None
        self.last_result = None

    # ------------------------------------------------------------------ window

    def window(self, v0: float, w0: float) -> FloatArray:
        """The (S, 2) sampled (v, w) pairs of the dynamic window around the last command."""
        c, lim = self.config, self.limits
        v_lo = max(lim.min_linear, v0 - lim.linear_accel * c.control_dt)
        v_hi = min(lim.max_linear, v0 + lim.linear_accel * c.control_dt)
        w_lo = max(-lim.max_angular, w0 - lim.angular_accel * c.control_dt)
        w_hi = min(lim.max_angular, w0 + lim.angular_accel * c.control_dt)
        if v_lo > v_hi:  # last command outside the limits (a new limit, a manual command): come back inside
            v_lo = v_hi = min(max(v0, lim.min_linear), lim.max_linear)
        if w_lo > w_hi:
            w_lo = w_hi = min(max(w0, -lim.max_angular), lim.max_angular)
        vs = np.linspace(v_lo, v_hi, c.linear_samples)
        ws = np.linspace(w_lo, w_hi, c.angular_samples)
        if w_lo < 0 < w_hi:
            ws = np.union1d(ws, [0.0])
        vv, ww = np.meshgrid(vs, ws, indexing="ij")
        samples = np.column_stack((vv.ravel(), ww.ravel()))
        track = np.abs(samples[:, 0]) + np.abs(samples[:, 1]) * lim.track_width / 2
        return samples[track <= lim.max_track_speed + 1e-9]

    # ------------------------------------------------------------------ compute

    def _ray_free(self, ends: FloatArray, field: DistanceField | None) -> FloatArray:
        """Free distance ahead of each end pose along its heading, up to ``ray_length`` (body-wide check)."""
        length = self.config.ray_length
        if field is None or length <= 0:
            return np.full(len(ends), length)
        steps = np.linspace(0.1, length, max(2, round(length / 0.1)))
        front = self.half_length
        cos, sin = np.cos(ends[:, 2]), np.sin(ends[:, 2])
        px = ends[:, 0, None] + cos[:, None] * (front + steps[None, :])
        py = ends[:, 1, None] + sin[:, None] * (front + steps[None, :])
        blocked = field(px, py) < self.half_width + self.config.safety_margin
        first = np.where(blocked.any(axis=1), np.argmax(blocked, axis=1), len(steps))
        return np.concatenate(([0.0], steps))[first]

    def _near(self, pose: Pose2D, obstacles: FloatArray) -> FloatArray:
        """The obstacle points any rollout of this cycle could come near."""
        reach = math.hypot(self.half_length, self.half_width) + self.limits.max_linear * self.config.predict_time + 0.2
        return obstacles[np.hypot(obstacles[:, 0] - pose.x, obstacles[:, 1] - pose.y) <= reach]

    def _exact_clearance(self, traj: FloatArray, near: FloatArray) -> FloatArray:
        """Body-rectangle distance to the obstacle points ``near`` (from :meth:`_near`) at each step of each
        rollout (S, n); the points themselves, not the field (as the safety guard measures)."""
        if len(near) == 0:
            return np.full(traj.shape[:2], math.inf)
        x, y, yaw = traj[..., 0, None], traj[..., 1, None], traj[..., 2, None]  # (S, n, 1)
        dx, dy = near[:, 0] - x, near[:, 1] - y
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)  # (S, n, P, 2)
        return rectangle_distance(local, self.half_length, self.half_width).min(axis=2)

    def obstacles_of(self, inputs: ControlInput) -> FloatArray:
        if inputs.obstacles is not None:
            obs = np.asarray(inputs.obstacles, dtype=np.float64).reshape(-1, 2)
        elif inputs.scan is not None:
            obs = scan_to_frame(inputs.scan, inputs.pose, self.lidar)
        else:
            obs = np.zeros((0, 2))
        if len(obs):
            obs = obs[np.all(np.isfinite(obs), axis=1)]
            p = inputs.pose
            near = (obs[:, 0] - p.x) ** 2 + (obs[:, 1] - p.y) ** 2 <= self.config.obstacle_range**2
            obs = obs[near]
        return obs

    def _cursor_for(self, inputs: ControlInput) -> PathCursor:
        if inputs.path is None or len(inputs.path) == 0:
            raise ControllerError(f"{self.instance_id}: DWA needs a path (its last point is the local goal)")
        key = id(inputs.path)
        if self._cursor is None or key != self._path_key:
            self._cursor = PathCursor(densify(inputs.path.points, 0.05))
            self._path_tree = cKDTree(densify(inputs.path.points, 0.02))
            self._path_key = key
        return self._cursor

    def compute(self, inputs: ControlInput) -> VelocityCommand:
        c, pose = self.config, inputs.pose
        cursor = self._cursor_for(inputs)
        goal = cursor.points[-1]
        self.cycles += 1
        if math.hypot(goal[0] - pose.x, goal[1] - pose.y) < c.goal_tolerance:
            self.last_result = None
            return VelocityCommand(inputs.stamp, 0.0, 0.0)
        proj = cursor.project(pose.x, pose.y)
        carrot = cursor.point_at(proj.s + c.carrot_distance)

        samples = self.window(inputs.velocity.linear, inputs.velocity.angular)
        v, w = samples[:, 0], samples[:, 1]
        traj = rollout(pose.x, pose.y, pose.yaw, v, w, self.times)  # (S, n, 3)
        n_s, n_t = traj.shape[0], traj.shape[1]

        # clearance of the footprint circles at every step, and at the start pose
        obstacles = self.obstacles_of(inputs)
        cap = c.clearance_cap
        field: DistanceField | None = None
        if len(obstacles):
            body = math.hypot(self.half_length, self.half_width)
            half = self.limits.max_linear * c.predict_time + body + c.clearance_cap + c.ray_length + 0.1
            field = DistanceField(
                obstacles, (pose.x, pose.y), half, c.field_resolution, cap, point_radius=c.point_radius
            )
            step_clear = np.minimum(field.along(traj, self.outline), cap)
            start = np.array([[[pose.x, pose.y, pose.yaw]]])
            start_clear = float(min(field.along(start, self.outline)[0, 0], cap))
        else:
            step_clear = np.full((n_s, n_t), cap)
            start_clear = cap
        min_clear = step_clear.min(axis=1)

        # the start's clearance on the exact body outline: the outline points, 6 cm apart, can straddle
        # the nearest obstacle point and read it farther than the rollouts, which pass it at other offsets
        near = self._near(pose, obstacles)
        now = math.inf
        if len(near):
            now = float(rectangle_distance(to_body(near, pose), self.half_length, self.half_width).min())
            start_clear = min(start_clear, now - c.point_radius)
        escape = start_clear < c.safety_margin
        colliding = step_clear < c.safety_margin
        first = np.where(colliding.any(axis=1), np.argmax(colliding, axis=1), n_t)
        t_collision = np.where(first < n_t, self.times[np.minimum(first, n_t - 1)], np.inf)
        if escape:
            # already inside the margin: allow standing still and motions that never bring the body nearer
            # to an obstacle point than it is now (as the safety guard judges), measured on the points
            # themselves: the distance field bottoms out at -point_radius on an obstacle's cell, so a
            # rollout deeper into it looked no worse than standing there, and a tolerance of half a
            # field cell per cycle let the body creep on into it cycle by cycle
            per_step = self._exact_clearance(traj, near)
            nearer = per_step < now - 1e-3
            admissible = ~nearer.any(axis=1) | ((v == 0.0) & (w == 0.0))
            # and the costs on the same measure: a rollout collides where it comes nearer than now (on
            # the field, standing still could read clearer than driving straight on past the obstacle)
            first = np.where(nearer.any(axis=1), np.argmax(nearer, axis=1), n_t)
            t_collision = np.where(first < n_t, self.times[np.minimum(first, n_t - 1)], np.inf)
            min_clear = np.clip(per_step.min(axis=1) - c.point_radius, 0.0, cap)
        else:
            t_stop = (
                np.maximum(np.abs(v) / self.limits.linear_accel, np.abs(w) / self.limits.angular_accel)
                + c.reaction_time
            )
            admissible = t_collision > t_stop
        # Fox et al.'s dist(v, w): how far the base gets along the arc before it would collide, and,
        # when it does not within the horizon, how far it could go on along its end heading
        reach = max(self.limits.max_linear * c.predict_time, 1e-6)
        arc = np.abs(v) * np.minimum(t_collision, c.predict_time)
        ray_free = self._ray_free(traj[:, -1, :], field)
        free_run = np.where(np.isfinite(t_collision), arc, arc + ray_free)
        collision = 1.0 - np.clip(free_run / (reach + c.ray_length), 0.0, 1.0)
        end = traj[:, -1, :]
        to_carrot = np.arctan2(carrot[1] - end[:, 1], carrot[0] - end[:, 0])
        heading = np.abs((to_carrot - end[:, 2] + math.pi) % (2 * math.pi) - math.pi) / math.pi
        path_dist = self._path_tree.query(end[:, :2])[0] / c.path_scale
        d_now = math.hypot(carrot[0] - pose.x, carrot[1] - pose.y)
        d_end = np.hypot(carrot[0] - end[:, 0], carrot[1] - end[:, 1])
        progress = np.clip((d_end - d_now) / reach, -1.0, 1.0)
        clearance = 1.0 - np.clip(min_clear, 0.0, cap) / cap
        speed = (self.limits.max_linear - v) / max(self.limits.max_linear, 1e-6)
        cost = (
            c.heading_weight * heading
            + c.path_weight * path_dist
            + c.progress_weight * progress
            + c.clearance_weight * clearance
            + c.collision_weight * collision
            + c.speed_weight * speed
        )
        if c.clearance_m > 0 and not escape:
            # measured to the obstacle points themselves (the field less the points' disc radius); graded by the
            # clearance a rollout loses below clearance_m, or below what the body has now when that is less (a
            # narrow gap): crawling keeps the clearance no better than driving on does
            target = min(c.clearance_m, start_clear + c.point_radius)
            short = np.clip((target - (min_clear + c.point_radius)) / c.clearance_m, 0.0, 1.0)
            cost = cost + CLEARANCE_PENALTY * short
        cost = np.where(admissible, cost, np.inf)
        best = int(np.argmin(cost)) if admissible.any() else -1
        self.last_result = DwaResult(samples, traj, min_clear, admissible, cost, best, carrot, escape)
        if best < 0:
            raise NoValidTrajectory(
                f"{self.instance_id}: no admissible trajectory among {n_s} samples "
                f"(start clearance {start_clear:.3f} m, {len(obstacles)} obstacle points within "
                f"{c.obstacle_range} m)"
            )
        return VelocityCommand(inputs.stamp, float(v[best]), float(w[best]))


PLUGINS = [DwaController]
