"""The trench simulator: world + robot state + physics, and what each sensor sees.

Quick use (library)::

    from trenchbot.sim.simulator import Simulation, snapshot
    from trenchbot.sim.world import load_world

    # what the sensors see from one pose (no physics, no noise unless asked):
    snap = snapshot("straight-10", x=3.0, y=0.0, yaw=0.0, pitch_deg=5.0)
    snap.scan            # core LaserScan, frame "laser", 720 beams
    snap.depth           # core DepthImage (metres, optical frame "camera_depth", CameraIntrinsics)
    snap.pose            # BodyPose: x, y, z, roll, pitch, yaw of base_link in the world

    # drive the robot (what the fake devices do under the runtime):
    sim = Simulation("straight-30", seed=1)
    sim.command(0.2, 0.2)            # track speeds, m/s
    sim.advance_to(5.0)              # physics at 200 Hz up to t = 5 s
    sim.state                        # RobotState: ground truth (x, y, z, roll, pitch, yaw, encoders...)
    sim.stats                        # collisions, refused steps/slopes, distance

    # the ground-truth occupancy grid for planners and for scoring SLAM maps:
    from trenchbot.sim.gtmap import ground_truth_grid
    grid = ground_truth_grid(sim.scene, resolution=0.05)

Worlds: a YAML file (see ``trenchbot.sim.world``), a built-in name (``straight-10``, ``straight-20``,
``straight-30``, ...) or a generated one (``trenchbot.sim.generator.generate_world``).

Under the runtime the simulator is the device plugin ``trench-sim`` and each sensor is its own
fake device plugin (``fake-lidar``, ``fake-depth``, ``fake-imu``, ``fake-chassis``, ``fake-env``,
``fake-ir``) that finds the simulator by instance id (``sim`` by default): see ``profiles/bench.yaml``
and ``trenchbot.sim.devices``. Ground truth leaves the simulator only as ``PoseStamped`` with
frame_id ``ground_truth``, for recording and evaluation; no algorithm may read it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import (
    CameraIntrinsics,
    DepthImage,
    Header,
    LaserScan,
    Transform3D,
)
from trenchbot.core.profile import RobotSpec
from trenchbot.sim.geometry import raster_bilinear
from trenchbot.sim.physics import MotionParams, RobotState, attitude_matrix, evaluate_pose, imu_kinematics
from trenchbot.sim.scene import Scene, build_scene
from trenchbot.sim.sensors import (
    ASTRA_HFOV_DEG,
    ASTRA_VFOV_DEG,
    BodyPose,
    depth_image,
    scan_ranges,
)
from trenchbot.sim.world import World, load_world

GRAVITY = 9.80665

_SCENE_CACHE: dict[str, Scene] = {}


def scene_for(world: World) -> Scene:
    """The compiled scene of a world, cached by content (worlds are immutable once loaded)."""
    key = world.model_dump_json()
    scene = _SCENE_CACHE.get(key)
    if scene is None:
        if len(_SCENE_CACHE) > 8:
            _SCENE_CACHE.clear()
        scene = build_scene(world)
        _SCENE_CACHE[key] = scene
    return scene


def motion_params(robot: RobotSpec, **overrides: Any) -> MotionParams:
    return MotionParams(
        length=robot.length,
        width=robot.width,
        track_width=robot.track_width,
        max_step=robot.max_step,
        max_slope_deg=robot.max_slope_deg,
        top_height=robot.top_height,
        max_track_speed=robot.max_linear_speed + robot.max_angular_speed * robot.track_width / 2,
        track_accel=robot.max_linear_accel * 2,
        **overrides,
    )


@dataclass
class SimStats:
    collisions: int = 0
    wall_collisions: int = 0
    obstacle_collisions: int = 0
    refused_steps: int = 0
    refused_slopes: int = 0
    distance_m: float = 0.0
    blocked_s: float = 0.0
    collision_log: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "collisions": self.collisions,
            "wall_collisions": self.wall_collisions,
            "obstacle_collisions": self.obstacle_collisions,
            "refused_steps": self.refused_steps,
            "refused_slopes": self.refused_slopes,
            "distance_m": round(self.distance_m, 4),
            "blocked_s": round(self.blocked_s, 3),
            "collision_log": self.collision_log[:50],
        }


class Simulation:
    """World + robot + physics, stepped at a fixed rate on demand (``advance_to``)."""

    def __init__(
        self,
        world: World | str | Path,
        robot: RobotSpec | None = None,
        *,
        seed: int = 0,
        rng: np.random.Generator | None = None,
        physics_rate_hz: float = 200.0,
        motion: MotionParams | None = None,
        start: tuple[float, float, float] | None = None,
        history_s: float = 5.0,
    ) -> None:
        self.world = load_world(world) if not isinstance(world, World) else world
        self.scene = scene_for(self.world)
        self.robot = robot or RobotSpec()
        self.motion = motion or motion_params(self.robot)
        self.rate = float(physics_rate_hz)
        self.dt = 1.0 / self.rate
        self.rng = rng if rng is not None else np.random.default_rng(np.random.SeedSequence([seed, 0x5171]))
        self.stats = SimStats()
        self.step_index = 0
        self._cmd = (0.0, 0.0)
        self._slip_ou = 0.0
        self._armed = True  # the next contact is a new collision / refusal
        self._contact_pose = (0.0, 0.0, 0.0)
        self._rects = np.ascontiguousarray(
            self.scene.blockers.blocking(self.motion.max_step, self.motion.top_height)
        )
        x, y, yaw = self.scene.start_pose() if start is None else self._start_from(start)
        self.state = RobotState(t=0.0, x=x, y=y, yaw=yaw)
        z, roll, pitch, _, wall, hit = self._evaluate(x, y, yaw, 0.0, 0.0)
        if wall or hit >= 0:
            where = "a wall" if wall else self.scene.blockers.labels[hit] if hit < len(self.scene.blockers.labels) else "an obstacle"
            raise ConfigError(f"the robot's start pose ({x:.2f}, {y:.2f}) touches {where}", key_path="start")
        self.state.z, self.state.roll, self.state.pitch = z, roll, pitch
        self.state.accel = self._specific_force_static(roll, pitch)
        self.history: deque[RobotState] = deque(maxlen=max(4, int(history_s * self.rate) + 1))
        self.history.append(self.state.copy())
        self._prev_pos = np.array([[x, y, z], [x, y, z]], dtype=np.float64)
        self._prev_rot = attitude_matrix(roll, pitch, yaw)

    def _start_from(self, start: tuple[float, float, float]) -> tuple[float, float, float]:
        at, offset, heading_deg = start
        main = self.scene.main
        if not 0 <= at <= main.length or abs(offset) > main.half_width:
            raise ConfigError(f"start {start} is outside the trench", key_path="start")
        x, y = main.to_world(at, offset)
        return x, y, main.heading(at) + math.radians(heading_deg)

    @staticmethod
    def _specific_force_static(roll: float, pitch: float) -> tuple[float, float, float]:
        r = attitude_matrix(roll, pitch, 0.0)
        f = r.T @ np.array([0.0, 0.0, GRAVITY])
        return (float(f[0]), float(f[1]), float(f[2]))

    # ------------------------------------------------------------------ commands and time

    def command(self, left: float, right: float) -> None:
        """Track speed set points (m/s), from now on."""
        lim = self.motion.max_track_speed
        self._cmd = (float(np.clip(left, -lim, lim)), float(np.clip(right, -lim, lim)))

    @property
    def time(self) -> float:
        return self.step_index * self.dt

    def advance_to(self, t: float) -> None:
        """Step the physics until the simulated time reaches ``t`` (never backwards)."""
        target = math.floor(t * self.rate + 1e-9)
        while self.step_index < target:
            self._step()

    def state_at(self, t: float) -> RobotState:
        """The ground-truth state at the physics step nearest ``t`` (advancing if needed)."""
        k = round(t * self.rate)
        if k > self.step_index:
            self.advance_to(k * self.dt)
        first = self.step_index - len(self.history) + 1
        if k < first:
            raise ConfigError(f"simulator history holds t >= {first * self.dt:.3f} s, asked for t = {t:.3f} s")
        return self.history[k - first]

    def body_pose(self, state: RobotState | None = None) -> BodyPose:
        s = state or self.state
        return BodyPose(s.x, s.y, s.z, s.roll, s.pitch, s.yaw)

    # ------------------------------------------------------------------ physics

    def _evaluate(self, x: float, y: float, yaw: float, direction: float, t: float) -> tuple[float, float, float, float, bool, int]:
        rects = self._rects
        if self.scene.moving:
            moving = np.array([m.blocker(t) for m in self.scene.moving])
            moving = moving[(moving[:, 5] < self.motion.top_height) & (moving[:, 6] > self.motion.max_step)]
            if moving.size:
                rects = np.ascontiguousarray(np.vstack((moving, rects)))
        r = self.scene.raster
        return evaluate_pose(
            r.height_filled, r.clearance, r.origin[0], r.origin[1], r.resolution, rects,
            x, y, yaw, self.motion.length, self.motion.width, self.motion.track_width, direction,
        )

    def _step(self) -> None:
        m = self.motion
        dt = self.dt
        s = self.state
        t_new = (self.step_index + 1) * dt
        # 1. tracks follow their commands within the acceleration limit
        dv = m.track_accel * dt
        left = s.track_left + min(dv, max(-dv, self._cmd[0] - s.track_left))
        right = s.track_right + min(dv, max(-dv, self._cmd[1] - s.track_right))
        # 2. slip
        r = self.scene.raster
        floor_slip = raster_bilinear(r.slip, r.origin[0], r.origin[1], r.resolution, s.x, s.y)
        if m.slip_noise > 0:  # Ornstein-Uhlenbeck fluctuation, stronger on sand
            k = dt / m.slip_tau
            self._slip_ou += -self._slip_ou * k + m.slip_noise * math.sqrt(2 * k) * self.rng.standard_normal()
        slip = min(0.9, max(0.0, m.base_slip + floor_slip + self._slip_ou * (0.5 + floor_slip * 5)))
        v_kin = (left + right) / 2
        w_kin = (right - left) / m.track_width
        v = v_kin * (1 - slip)
        w = w_kin * (1 - min(0.9, m.turn_slip + slip))
        # 3. propose, then check
        yaw_mid = s.yaw + w * dt / 2
        horizontal = v * dt * math.cos(s.pitch)  # the tracks move the robot along the ground
        nx = s.x + horizontal * math.cos(yaw_mid)
        ny = s.y + horizontal * math.sin(yaw_mid)
        nyaw = s.yaw + w * dt
        direction = 1.0 if v > 1e-6 else (-1.0 if v < -1e-6 else 0.0)
        moved = abs(v) > 1e-9 or abs(w) > 1e-9
        enc_l, enc_r = s.enc_left + left * dt, s.enc_right + right * dt
        contact = False
        if moved:
            z, roll, pitch, rise, wall, hit = self._evaluate(nx, ny, nyaw, direction, t_new)
            limit = math.radians(m.max_slope_deg)
            if wall or hit >= 0:
                contact = True
                if self._armed:
                    self._armed = False
                    self._contact_pose = (s.x, s.y, s.yaw)
                    self.stats.collisions += 1
                    kind = "wall" if wall else "obstacle"
                    if wall:
                        self.stats.wall_collisions += 1
                    else:
                        self.stats.obstacle_collisions += 1
                    self.stats.collision_log.append({"t": round(t_new, 3), "x": round(s.x, 3), "y": round(s.y, 3), "with": kind})
                left = right = 0.0  # the robot stops: tracks stall against the obstacle
                enc_l, enc_r = s.enc_left, s.enc_right
                nx, ny, nyaw, v, w = s.x, s.y, s.yaw, 0.0, 0.0
                z, roll, pitch = s.z, s.roll, s.pitch
            elif rise > m.max_step or abs(pitch) > limit or abs(roll) > limit:
                if self._armed:
                    self._armed = False
                    self._contact_pose = (s.x, s.y, s.yaw)
                    if rise > m.max_step:
                        self.stats.refused_steps += 1
                    else:
                        self.stats.refused_slopes += 1
                contact = True
                left = right = 0.0
                enc_l, enc_r = s.enc_left, s.enc_right
                nx, ny, nyaw, v, w = s.x, s.y, s.yaw, 0.0, 0.0
                z, roll, pitch = s.z, s.roll, s.pitch
        else:
            z, roll, pitch = s.z, s.roll, s.pitch
        if contact:
            self.stats.blocked_s += dt
        elif not self._armed:
            # a new contact counts once the robot has moved clear of the last one (2 cm or 3 deg)
            cx, cy, cyaw = self._contact_pose
            if math.hypot(nx - cx, ny - cy) > 0.02 or abs(math.remainder(nyaw - cyaw, math.tau)) > math.radians(3):
                self._armed = True
        # 4. suspension filter, IMU quantities from the 3D trajectory
        a = dt / (m.suspension_tau + dt) if m.suspension_tau > 0 else 1.0
        fz = s.z + a * (z - s.z)
        froll = s.roll + a * (roll - s.roll)
        fpitch = s.pitch + a * (pitch - s.pitch)
        fbx, fby, fbz, gx, gy, gz = imu_kinematics(
            self._prev_pos, nx, ny, fz, self._prev_rot, froll, fpitch, nyaw, dt, GRAVITY, self.step_index >= 1
        )
        self.stats.distance_m += math.hypot(nx - s.x, ny - s.y)
        self.state = RobotState(
            t=t_new, x=nx, y=ny, z=fz, roll=froll, pitch=fpitch, yaw=math.atan2(math.sin(nyaw), math.cos(nyaw)),
            v=v, w=w, track_left=left, track_right=right, enc_left=enc_l, enc_right=enc_r,
            accel=(fbx, fby, fbz),
            gyro=(gx, gy, gz),
            contact=contact, water=raster_bilinear(r.water, r.origin[0], r.origin[1], r.resolution, nx, ny),
        )
        self.step_index += 1
        self.history.append(self.state)

    # ------------------------------------------------------------------ placing the robot

    def rest_pose(self, x: float, y: float, yaw: float) -> BodyPose:
        """The pose the body takes resting on the floor at (x, y, yaw)."""
        z, roll, pitch, *_ = self._evaluate(x, y, yaw, 0.0, self.time)
        return BodyPose(x, y, z, roll, pitch, yaw)


# --------------------------------------------------------------------------- snapshots


def default_intrinsics(width: int = 320, height: int = 240) -> CameraIntrinsics:
    return CameraIntrinsics.from_fov(width, height, ASTRA_HFOV_DEG, ASTRA_VFOV_DEG)


def make_scan(ranges: np.ndarray, stamp: float, *, rate_hz: float = 10.0, range_min: float = 0.15,
              range_max: float = 12.0, angle_min: float = -math.pi, frame_id: str = "laser") -> LaserScan:
    beams = ranges.size
    inc = 2 * math.pi / beams
    out = np.asarray(ranges, dtype=np.float64).copy()
    out[~np.isfinite(out) | (out < range_min) | (out > range_max)] = np.nan
    return LaserScan(
        Header(stamp, frame_id),
        angle_min=angle_min,
        angle_max=angle_min + (beams - 1) * inc,
        angle_increment=inc,
        time_increment=1.0 / rate_hz / beams,
        scan_time=1.0 / rate_hz,
        range_min=range_min,
        range_max=range_max,
        ranges=out.astype(np.float32),
    )


def make_depth(depth: np.ndarray, intrinsics: CameraIntrinsics, stamp: float, *, range_min: float = 0.6,
               range_max: float = 8.0, frame_id: str = "camera_depth") -> DepthImage:
    out = np.asarray(depth, dtype=np.float64).copy()
    out[~np.isfinite(out) | (out < range_min) | (out > range_max)] = np.nan
    return DepthImage(Header(stamp, frame_id), out.astype(np.float32), intrinsics, range_min, range_max)


@dataclass
class Snapshot:
    pose: BodyPose
    scan: LaserScan
    depth: DepthImage
    lidar_origin: np.ndarray
    camera_origin: np.ndarray
    world: World
    robot: RobotSpec

    def summary(self) -> dict[str, Any]:
        r = self.scan.ranges
        d = self.depth.depth
        valid = np.isfinite(d)
        return {
            "world": self.world.name,
            "pose": {
                "x": self.pose.x, "y": self.pose.y, "z": self.pose.z, "yaw_deg": math.degrees(self.pose.yaw),
                "pitch_deg": math.degrees(self.pose.pitch), "roll_deg": math.degrees(self.pose.roll),
            },
            "lidar_origin": [round(float(v), 4) for v in self.lidar_origin],
            "scan": {
                "frame_id": self.scan.header.frame_id,
                "angle_min": self.scan.angle_min,
                "angle_increment": self.scan.angle_increment,
                "range_min": self.scan.range_min,
                "range_max": self.scan.range_max,
                "valid_beams": int(self.scan.valid_mask.sum()),
                "ranges": [None if not math.isfinite(float(v)) else round(float(v), 4) for v in r],
            },
            "depth": {
                "frame_id": self.depth.header.frame_id,
                "width": self.depth.intrinsics.width,
                "height": self.depth.intrinsics.height,
                "fx": self.depth.intrinsics.fx,
                "fy": self.depth.intrinsics.fy,
                "cx": self.depth.intrinsics.cx,
                "cy": self.depth.intrinsics.cy,
                "valid_fraction": round(float(valid.mean()), 4),
                "min_m": round(float(np.nanmin(d)), 4) if valid.any() else None,
                "median_m": round(float(np.nanmedian(d)), 4) if valid.any() else None,
                "max_m": round(float(np.nanmax(d)), 4) if valid.any() else None,
                "column_min_m": [None if not np.isfinite(v) else round(float(v), 4)
                                 for v in np.where(valid.any(axis=0), np.nanmin(np.where(valid, d, np.inf), axis=0), np.nan)],
            },
        }


def snapshot(
    world: World | str | Path,
    x: float,
    y: float,
    yaw: float = 0.0,
    *,
    pitch_deg: float | None = None,
    roll_deg: float | None = None,
    z: float | None = None,
    robot: RobotSpec | None = None,
    t: float = 0.0,
    depth_width: int = 320,
    depth_height: int = 240,
    noise: bool = False,
    seed: int = 0,
) -> Snapshot:
    """What the LIDAR and the depth camera see with the robot at (x, y, yaw) (world frame, rad).

    The body rests on the floor there (z, pitch, roll from the terrain) unless ``pitch_deg`` /
    ``roll_deg`` / ``z`` override it (positive pitch = nose down). Noise-free unless ``noise``.
    """
    w = load_world(world) if not isinstance(world, World) else world
    robot = robot or RobotSpec()
    scene = scene_for(w)
    params = motion_params(robot)
    r = scene.raster
    z0, roll0, pitch0, *_ = evaluate_pose(
        r.height_filled, r.clearance, r.origin[0], r.origin[1], r.resolution, np.zeros((0, 7)),
        x, y, yaw, params.length, params.width, params.track_width, 0.0,
    )
    pose = BodyPose(
        x, y,
        z0 if z is None else z,
        roll0 if roll_deg is None else math.radians(roll_deg),
        pitch0 if pitch_deg is None else math.radians(pitch_deg),
        yaw,
    )
    lidar = robot.mount("lidar").transform()
    cam = robot.mount("depth").transform()
    ranges = scan_ranges(scene, pose, lidar, t)
    k = default_intrinsics(depth_width, depth_height)
    depth, _, cam_pos, _ = depth_image(scene, pose, cam, k, t)
    if noise:
        from trenchbot.sim.noise import depth_noise, lidar_noise

        rng = np.random.default_rng(seed)
        ranges = lidar_noise(ranges, rng)
        depth = depth_noise(depth, rng)
    lidar_origin, _ = pose.sensor(lidar)
    return Snapshot(pose, make_scan(ranges, t), make_depth(depth, k, t), lidar_origin, cam_pos, w, robot)


def lidar_mount(robot: RobotSpec) -> Transform3D:
    return robot.mount("lidar").transform()
