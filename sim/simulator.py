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
from trenchbot.sim.physics import (
    AX,
    AZ,
    EVENT_OBSTACLE,
    EVENT_STEP,
    EVENT_WALL,
    STATE_SIZE,
    MotionParams,
    RobotState,
    attitude_matrix,
    evaluate_pose,
    step_batch,
)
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
_NO_NORMALS = np.zeros(0)
_NO_MOVING = np.zeros((1, 0, 7))
_FAR_RECT = np.array([1e9, 1e9, 0.0, 0.0, 0.0, 0.0, 0.0])


def _row_to_state(row: np.ndarray) -> RobotState:
    v = row.tolist()
    return RobotState(
        t=v[0], x=v[1], y=v[2], z=v[3], roll=v[4], pitch=v[5], yaw=v[6], v=v[7], w=v[8], track_left=v[9],
        track_right=v[10], enc_left=v[11], enc_right=v[12], accel=(v[13], v[14], v[15]), gyro=(v[16], v[17], v[18]),
        contact=v[19] > 0.5, water=v[20],
    )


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
        self._rects = np.ascontiguousarray(
            self.scene.blockers.blocking(self.motion.max_step, self.motion.top_height)
        )
        x, y, yaw = self.scene.start_pose() if start is None else self._start_from(start)
        z, roll, pitch, _, wall, hit = self._evaluate(x, y, yaw, 0.0, 0.0)
        if wall or hit >= 0:
            where = "a wall" if wall else self.scene.blockers.labels[hit] if hit < len(self.scene.blockers.labels) else "an obstacle"
            raise ConfigError(f"the robot's start pose ({x:.2f}, {y:.2f}) touches {where}", key_path="start")
        accel = self._specific_force_static(roll, pitch)
        self._state = np.zeros(STATE_SIZE)
        self._state[:7] = (0.0, x, y, z, roll, pitch, yaw)
        self._state[AX:AZ + 1] = accel
        self._aux = np.array([0.0, 1.0, 0.0, 0.0, 0.0])  # slip OU state, armed, last contact pose
        self._history = np.zeros((max(8, int(history_s * self.rate) + 1), STATE_SIZE))
        self._history[0] = self._state
        self._latest: RobotState | None = None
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
        n = target - self.step_index
        while n > 0:
            chunk = min(n, self._history.shape[0] // 2)
            self._run_batch(chunk)
            n -= chunk

    def _run_batch(self, n: int) -> None:
        m = self.motion
        normals = self.rng.standard_normal(n) if m.slip_noise > 0 else _NO_NORMALS
        if self.scene.moving:
            times = (self.step_index + 1 + np.arange(n)) * self.dt
            moving = np.array([[mo.blocker(t) for mo in self.scene.moving] for t in times])
            keep = (moving[..., 5] < m.top_height) & (moving[..., 6] > m.max_step)
            moving[~keep] = _FAR_RECT
        else:
            moving = _NO_MOVING
        params = np.array([
            m.track_accel, m.slip_tau, m.slip_noise, m.base_slip, m.turn_slip, m.track_width, m.max_step,
            math.radians(m.max_slope_deg), m.suspension_tau, m.length, m.width, GRAVITY,
        ])
        r = self.scene.raster
        rows = np.empty((n, STATE_SIZE))
        events = np.empty((n, 4))
        n_events, blocked, distance = step_batch(
            self._state, self._aux, params, self._cmd[0], self._cmd[1], self.step_index, n, self.dt, normals,
            r.height_filled, r.clearance, r.slip, r.water, r.origin[0], r.origin[1], r.resolution, self._rects,
            moving, self._prev_pos, self._prev_rot, rows, events,
        )
        cap = self._history.shape[0]
        idx = (self.step_index + 1 + np.arange(n)) % cap
        self._history[idx] = rows
        self.step_index += n
        self._latest = None
        st = self.stats
        st.blocked_s += blocked
        st.distance_m += distance
        for kind, t_ev, x_ev, y_ev in events[:n_events]:
            if kind in (EVENT_WALL, EVENT_OBSTACLE):
                st.collisions += 1
                if kind == EVENT_WALL:
                    st.wall_collisions += 1
                else:
                    st.obstacle_collisions += 1
                st.collision_log.append({"t": round(float(t_ev), 3), "x": round(float(x_ev), 3), "y": round(float(y_ev), 3),
                                         "with": "wall" if kind == EVENT_WALL else "obstacle"})
            elif kind == EVENT_STEP:
                st.refused_steps += 1
            else:
                st.refused_slopes += 1

    @property
    def state(self) -> RobotState:
        """The ground truth now (the latest physics step)."""
        if self._latest is None:
            self._latest = _row_to_state(self._state)
        return self._latest

    def state_at(self, t: float) -> RobotState:
        """The ground-truth state at the physics step nearest ``t`` (advancing if needed)."""
        k = round(t * self.rate)
        if k > self.step_index:
            self.advance_to(k * self.dt)
        if k == self.step_index:
            return self.state
        cap = self._history.shape[0]
        first = max(0, self.step_index - cap + 1)
        if k < first:
            raise ConfigError(f"simulator history holds t >= {first * self.dt:.3f} s, asked for t = {t:.3f} s")
        return _row_to_state(self._history[k % cap])

    def rows_at(self, times: list[float]) -> np.ndarray:
        """Raw state rows (see ``physics.STATE_SIZE`` layout) at the physics steps nearest ``times``."""
        ks = np.rint(np.asarray(times) * self.rate).astype(np.int64)
        if ks.size and ks.max() > self.step_index:
            self.advance_to(int(ks.max()) * self.dt)
        cap = self._history.shape[0]
        first = max(0, self.step_index - cap + 1)
        if ks.size and ks.min() < first:
            raise ConfigError(f"simulator history holds t >= {first * self.dt:.3f} s, asked for t = {ks.min() * self.dt:.3f} s")
        return self._history[ks % cap]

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
