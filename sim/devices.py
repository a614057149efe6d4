"""Device plugins of the simulator: ``trench-sim`` and the fake sensors and chassis that read it.

Each fake sits behind the same :class:`~trenchbot.core.kinds.Device` interface as its hardware
driver (``read(until)`` returns the messages stamped up to ``until``) and finds the simulator by
instance id (``params.sim``, default ``sim``). Sensor mounts come from the profile's robot spec.
Every random stream is ``context.rng(instance_id)``: same seed, same data.

Fault injection (docs/simulator.md, Fault injection): every fake's ``faults`` param takes a list of
``{kind: silence|garbage|disconnect|freeze, at_s, for_s[, rate]}`` (:mod:`trenchbot.core.faults`), at_s on
the simulated clock. The fake still renders each message (noise streams and encoder counts run on as
without the fault) and then sends nothing (silence, disconnect), its last message again with its old
stamp (freeze) or the message with a fraction ``rate`` of its values made NaN / infinite / huge (garbage;
seeded by ``context.rng(instance_id + ':faults')``). A disconnected chassis also loses the track commands
sent to it (its watchdog then stops the tracks). The counts are in summary.json under ``faults``.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError
from trenchbot.core.faults import FAULTS_DESCRIPTION, Faults, FaultSchedule, MessageFaults
from trenchbot.core.kinds import Actuator, Device
from trenchbot.core.messages import (
    GAS_UNITS,
    GROUND_TRUTH_FRAME,
    Attitude,
    CameraIntrinsics,
    DepthImage,
    GasReading,
    GasSpecies,
    Header,
    HumidityReading,
    Image,
    ImuSample,
    Message,
    Pose2D,
    PoseStamped,
    TemperatureReading,
    TrackCommand,
    WaterLevelReading,
    WheelOdometry,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.sim.noise import NoiseTable, lidar_noise
from trenchbot.sim.physics import AX, AZ, GX, GZ
from trenchbot.sim.raycast import finish_depth
from trenchbot.sim.sensors import (
    ASTRA_HFOV_DEG,
    ASTRA_VFOV_DEG,
    backproject,
    depth_image,
    gas_at,
    humidity_at,
    inverse_depth,
    scan_ranges,
    temperature_at,
)
from trenchbot.sim.simulator import Simulation, make_scan

log = logging.getLogger("trenchbot.sim.devices")


class TrenchSim(Device):
    """The trench simulator (world, robot physics); publishes ground truth as frame 'ground_truth'."""

    name: ClassVar[str] = "trench-sim"

    class Config(PluginConfig):
        world: str = Field("straight-30", description="world YAML path or built-in world name")
        physics_rate_hz: float = Field(200.0, gt=0, description="physics and IMU base rate")
        ground_truth_rate_hz: float = Field(50.0, ge=0, description="0 = do not publish ground truth")
        start: tuple[float, float, float] | None = Field(
            None, description="override the world's start: at (m), offset (m), heading (deg)"
        )
        base_slip: float = Field(0.02, ge=0, lt=1)
        turn_slip: float = Field(0.10, ge=0, lt=1)
        slip_noise: float = Field(0.02, ge=0)
        history_s: float = Field(5.0, gt=0, description="how far back the fakes may ask for a state")

    config: Config

    def on_configure(self) -> None:
        from trenchbot.sim.simulator import motion_params

        c = self.config
        robot = self.context.robot
        motion = motion_params(robot, base_slip=c.base_slip, turn_slip=c.turn_slip, slip_noise=c.slip_noise)
        self.sim = Simulation(
            c.world,
            robot,
            rng=self.context.rng(self.instance_id),
            physics_rate_hz=c.physics_rate_hz,
            motion=motion,
            start=c.start,
            history_s=c.history_s,
        )
        self._gt_n = 0
        self.before_advance: list[Callable[[float], None]] = []

    def advance_to(self, until: float) -> None:
        """Step the simulation to ``until``; every fake advances it through here.

        The hooks in :attr:`before_advance` run first with the target time, so that a device can
        act at a moment inside the step (the chassis watchdog cuts the tracks at its deadline,
        not at the next control tick).
        """
        for hook in list(self.before_advance):
            hook(until)
        self.sim.advance_to(until)

    def read(self, until: float) -> Sequence[Message]:
        self.advance_to(until)
        out: list[Message] = []
        rate = self.config.ground_truth_rate_hz
        if rate <= 0:
            return out
        while (self._gt_n + 1) / rate <= until + 1e-9:
            self._gt_n += 1
            stamp = self._gt_n / rate
            s = self.sim.state_at(stamp)
            out.append(
                PoseStamped(Header(stamp, GROUND_TRUTH_FRAME), Pose2D(s.x, s.y, s.yaw), Attitude(s.roll, s.pitch, s.yaw), s.z)
            )
        return out

    def stats(self) -> dict[str, Any]:
        return self.sim.stats.as_dict()

    def report(self) -> dict[str, Any]:
        """Ground-truth figures for summary.json (evaluation only): collisions, refusals, distance."""
        stats = self.stats()
        return {
            "collisions": stats["collisions"],
            "ground_truth": {k: v for k, v in stats.items() if k != "collisions"},
        }


class _SimFake(Device):
    """Base of the fakes: finds the simulator instance, advances it, takes states from it."""

    class Config(PluginConfig):
        sim: str = Field("sim", description="instance id of the trench-sim device")
        faults: Faults = Field(default_factory=list, description=FAULTS_DESCRIPTION)

    @classmethod
    def contract_setup(cls, context: RuntimeContext) -> dict[str, Any]:
        """For the contract tests: a small simulator peer under id 'sim'."""
        if "sim" not in context.instances:
            sim = TrenchSim({"world": "straight-10"}, context=context, instance_id="sim")
            sim.setup()
            context.instances["sim"] = sim
        return {"sim": "sim"}

    def on_configure(self) -> None:
        self._sim_device = self.context.instance(self.config.sim, TrenchSim)  # type: ignore[attr-defined]
        self.rng = self.context.rng(self.instance_id)
        self._n = 0
        schedule = FaultSchedule(self.config.faults, rng=self.context.rng(f"{self.instance_id}:faults"))  # type: ignore[attr-defined]
        self.faults = MessageFaults(schedule)

    @property
    def connected(self) -> bool:
        """False while a ``disconnect`` fault is active."""
        return self.faults.connected

    def _send(self, stamp: float, group: list[Message]) -> list[Message]:
        """What the device sends at ``stamp`` instead of ``group``: the faults applied (see the module docstring)."""
        if not self.faults:
            return group
        return self.faults.apply(stamp, group)

    def report(self) -> dict[str, Any]:
        """summary.json ``faults.<instance id>`` when the fake has faults: messages dropped, frozen, corrupted."""
        if not self.faults:
            return {}
        return {"faults": {self.instance_id: self.faults.report()}}  # type: ignore[attr-defined]

    @property
    def sim(self) -> Simulation:
        try:
            return self._sim_device.sim
        except AttributeError:
            raise DeviceError(f"{self.instance_id}: simulator {self.config.sim!r} is not configured") from None  # type: ignore[attr-defined]

    def _due(self, rate: float, until: float) -> list[float]:
        """Stamps n / rate not yet produced, up to ``until``."""
        _ = self.sim  # a DeviceError if the simulator is not configured
        self._sim_device.advance_to(until)
        stamps = []
        while (self._n + 1) / rate <= until + 1e-9:
            self._n += 1
            stamps.append(self._n / rate)
        return stamps


class FakeLidar(_SimFake):
    """Simulated 2D LIDAR (RPLIDAR A2-like): 3D rays in the tilted scan plane, noise, dropouts."""

    name: ClassVar[str] = "fake-lidar"

    class Config(_SimFake.Config):
        rate_hz: float = Field(10.0, gt=0)
        beams: int = Field(720, ge=8)
        range_min: float = Field(0.15, ge=0)
        range_max: float = Field(12.0, gt=0)
        sigma_m: float = Field(0.005, ge=0, description="range noise, constant part (m)")
        sigma_frac: float = Field(0.005, ge=0, description="range noise, proportional part")
        dropout: float = Field(0.01, ge=0, le=1, description="probability a beam returns nothing")
        mount: str = Field("lidar", description="robot.sensors entry")
        frame_id: str = "laser"
        skew_sectors: int = Field(
            1, ge=1, le=720,
            description="1: the whole scan from the pose at its stamp. N > 1: the rotation is cut into N "
            "sectors, each cast from the pose at its own time (motion skew, as a spinning LIDAR sees it); the "
            "stamp is then the time of the first beam (ROS convention) and the scan is returned once complete",
        )

    config: Config

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        mount = self.context.robot.mount(c.mount).transform()
        out: list[Message] = []
        period = 1.0 / c.rate_hz
        for end in self._due(c.rate_hz, until):
            if c.skew_sectors == 1:
                stamp = end
                state = self.sim.state_at(stamp)
                ranges = scan_ranges(self.sim.scene, self.sim.body_pose(state), mount, stamp, beams=c.beams,
                                     range_max=c.range_max)
            else:
                stamp = end - period
                ranges = np.empty(c.beams)
                bounds = np.linspace(0, c.beams, c.skew_sectors + 1).round().astype(int)
                inc = 2 * math.pi / c.beams
                for b0, b1 in itertools.pairwise(bounds.tolist()):
                    if b1 <= b0:
                        continue
                    t_beam = stamp + (b0 + b1 - 1) / 2 * period / c.beams
                    state = self.sim.state_at(t_beam)
                    ranges[b0:b1] = scan_ranges(self.sim.scene, self.sim.body_pose(state), mount, t_beam,
                                                beams=b1 - b0, angle_min=-math.pi + b0 * inc, angle_increment=inc,
                                                range_max=c.range_max)
            ranges = lidar_noise(ranges, self.rng, sigma_m=c.sigma_m, sigma_frac=c.sigma_frac, dropout=c.dropout)
            out += self._send(end, [make_scan(ranges, stamp, rate_hz=c.rate_hz, range_min=c.range_min,
                                              range_max=c.range_max, frame_id=c.frame_id)])
        return out


class FakeDepth(_SimFake):
    """Simulated depth camera (Astra Pro-like): 240 x 320 z-depth, noise growing with distance."""

    name: ClassVar[str] = "fake-depth"

    class Config(_SimFake.Config):
        rate_hz: float = Field(30.0, gt=0)
        width: int = Field(320, ge=8)
        height: int = Field(240, ge=8)
        hfov_deg: float = Field(ASTRA_HFOV_DEG, gt=0, lt=180)
        vfov_deg: float = Field(ASTRA_VFOV_DEG, gt=0, lt=180)
        range_min: float = Field(0.6, ge=0)
        range_max: float = Field(8.0, gt=0)
        sigma_a: float = Field(0.0012, ge=0, description="axial noise at 0.4 m (m)")
        sigma_b: float = Field(0.0019, ge=0, description="axial noise growth (m per m^2)")
        dropout: float = Field(0.005, ge=0, le=1)
        mount: str = "depth"
        frame_id: str = "camera_depth"

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        c = self.config
        self.intrinsics = CameraIntrinsics.from_fov(c.width, c.height, c.hfov_deg, c.vfov_deg)
        self.noise = NoiseTable(self.rng, max(1 << 21, 4 * c.width * c.height))

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        mount = self.context.robot.mount(c.mount).transform()
        out: list[Message] = []
        for stamp in self._due(c.rate_hz, until):
            state = self.sim.state_at(stamp)
            inv = inverse_depth(self.sim.scene, self.sim.body_pose(state), mount, self.intrinsics, stamp,
                                far=c.range_max + 0.5)
            n = inv.size
            depth = finish_depth(inv, self.noise.normal(n), self.noise.uniform(n), c.sigma_a, c.sigma_b,
                                 0.001, c.dropout, c.range_min, c.range_max)
            out += self._send(stamp, [DepthImage(Header(stamp, c.frame_id), depth, self.intrinsics, c.range_min,
                                                 c.range_max)])
        return out


class FakeImu(_SimFake):
    """Simulated IMU (MPU6050-like), 200 Hz: specific force and body rates with noise and bias walk."""

    name: ClassVar[str] = "fake-imu"

    class Config(_SimFake.Config):
        rate_hz: float = Field(200.0, gt=0, description="at most the simulator's physics rate")
        gyro_noise: float = Field(0.0009, ge=0, description="rad/s, 1 sigma per sample")
        accel_noise: float = Field(0.04, ge=0, description="m/s^2, 1 sigma per sample")
        gyro_bias: float = Field(0.001, ge=0, description="initial bias, 1 sigma per axis (rad/s)")
        accel_bias: float = Field(0.02, ge=0, description="initial bias, 1 sigma per axis (m/s^2)")
        gyro_bias_walk: float = Field(2e-5, ge=0, description="rad/s per sqrt(s)")
        accel_bias_walk: float = Field(2e-4, ge=0, description="m/s^2 per sqrt(s)")
        temperature_c: float | None = Field(None, description="report this die temperature (None = the trench air)")
        mount: str = "imu"
        frame_id: str = "imu"

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        c = self.config
        self.bg = self.rng.normal(0.0, c.gyro_bias, 3) if c.gyro_bias > 0 else np.zeros(3)
        self.ba = self.rng.normal(0.0, c.accel_bias, 3) if c.accel_bias > 0 else np.zeros(3)

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        rot = self.context.robot.mount(c.mount).transform().attitude.as_matrix().T  # body -> imu
        stamps = self._due(c.rate_hz, until)
        if not stamps:
            return []
        n = len(stamps)
        dt = 1.0 / c.rate_hz
        g_noise = self.rng.standard_normal((n, 3)) * c.gyro_noise
        a_noise = self.rng.standard_normal((n, 3)) * c.accel_noise
        g_walk = self.rng.standard_normal((n, 3)) * c.gyro_bias_walk * math.sqrt(dt)
        a_walk = self.rng.standard_normal((n, 3)) * c.accel_bias_walk * math.sqrt(dt)
        rows = self.sim.rows_at(stamps)
        gyro = rows[:, GX : GZ + 1] @ rot.T
        accel = rows[:, AX : AZ + 1] @ rot.T
        bg = self.bg + np.cumsum(g_walk, axis=0)
        ba = self.ba + np.cumsum(a_walk, axis=0)
        self.bg, self.ba = bg[-1].copy(), ba[-1].copy()
        g = (gyro + bg + g_noise).tolist()
        a = (accel + ba + a_noise).tolist()
        frame = c.frame_id
        temp = c.temperature_c
        out: list[Message] = [
            ImuSample(Header(stamp, frame), angular_velocity=tuple(gi), linear_acceleration=tuple(ai), temperature_c=temp)
            for stamp, gi, ai in zip(stamps, g, a, strict=True)
        ]
        if self.faults:
            out = [sent for stamp, sample in zip(stamps, out, strict=True) for sent in self._send(stamp, [sample])]
        return out


class FakeChassis(_SimFake, Actuator):
    """Simulated tracked chassis: track commands drive the sim robot; odometry from its encoders.

    Watchdog, as on the controller board: a command that moves the tracks holds for ``watchdog_s``
    of simulated time; when no further command has come by then, the tracks are commanded to zero
    at that moment (the simulator's deceleration limit then brings the robot to rest), the stop is
    counted, logged once (one warning per stall, however long it lasts) and reported under
    ``chassis`` in the run's summary. The next command re-arms it.
    """

    name: ClassVar[str] = "fake-chassis"

    class Config(_SimFake.Config):
        rate_hz: float = Field(50.0, gt=0, description="odometry rate")
        ticks_per_metre: float = Field(4000.0, gt=0, description="encoder resolution at the track")
        scale_error_left: float = Field(0.004, description="encoder scale error of the left track (fraction)")
        scale_error_right: float = Field(-0.003, description="encoder scale error of the right track (fraction)")
        watchdog_s: float | None = Field(
            0.5, gt=0, description="stop the tracks when no command has come for this long (simulated s); null = off"
        )
        frame_id: str = "odom"

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        s = self.sim.state
        self._odom = Pose2D(0.0, 0.0, 0.0)
        self._ticks = (self._count(s.enc_left, self.config.scale_error_left), self._count(s.enc_right, self.config.scale_error_right))
        self.commands: list[TrackCommand] = []
        self.lost_commands = 0  # sent while a disconnect fault was active
        self.stops = 0
        self.watchdog_stops = 0
        self.watchdog_times: list[float] = []  # simulated time of each watchdog stop
        self._deadline: float | None = None  # when the watchdog stops the tracks, if no command comes first
        self._sim_device.before_advance.append(self._watchdog)

    def on_close(self) -> None:
        sim_device = getattr(self, "_sim_device", None)
        hooks = getattr(sim_device, "before_advance", [])
        if self._watchdog in hooks:
            hooks.remove(self._watchdog)

    def _count(self, metres: float, error: float) -> int:
        return math.floor(metres * (1 + error) * self.config.ticks_per_metre)

    def send(self, command: TrackCommand) -> None:
        if self.faults and self.faults.state_at(self.sim.time) is not None and not self.faults.connected:
            self.lost_commands += 1  # disconnected: the command never reaches the board
            return
        self.commands.append(command)
        self.sim.command(command.left, command.right)
        timeout = self.config.watchdog_s
        moving = command.left != 0.0 or command.right != 0.0
        self._deadline = self.sim.time + timeout if timeout is not None and moving else None

    def stop(self) -> None:
        self.stops += 1
        self._deadline = None
        with contextlib.suppress(DeviceError):
            self.sim.command(0.0, 0.0)

    def _watchdog(self, until: float) -> None:
        """Before the simulator steps to ``until``: past the deadline, stop the tracks at the deadline."""
        deadline = self._deadline
        if deadline is None or deadline > until + 1e-9:
            return
        self._deadline = None
        self.sim.advance_to(deadline)
        self.sim.command(0.0, 0.0)
        self.watchdog_stops += 1
        self.watchdog_times.append(round(deadline, 3))
        last = self.commands[-1] if self.commands else None
        log.warning(
            "%s: no track command for %.2f s (last: left %.3f, right %.3f m/s): watchdog stopped the tracks at t = %.2f s",
            self.instance_id, self.config.watchdog_s, last.left if last else 0.0, last.right if last else 0.0, deadline,
        )

    def report(self) -> dict[str, Any]:
        """summary.json ``chassis``: commands received, stop() calls, watchdog timeout, stops and their times
        (and ``faults``, with the commands lost while disconnected, when the chassis has faults)."""
        out = {
            "chassis": {
                "commands": len(self.commands),
                "stops": self.stops,
                "watchdog_s": self.config.watchdog_s,
                "watchdog_stops": self.watchdog_stops,
                "watchdog_stop_times_s": self.watchdog_times[:20],
            }
        }
        if self.faults:
            out["faults"] = {self.instance_id: {**self.faults.report(), "lost_commands": self.lost_commands}}
        return out

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        tw = self.context.robot.track_width
        out: list[Message] = []
        for stamp in self._due(c.rate_hz, until):
            s = self.sim.state_at(stamp)
            ticks = (self._count(s.enc_left, c.scale_error_left), self._count(s.enc_right, c.scale_error_right))
            dl = (ticks[0] - self._ticks[0]) / c.ticks_per_metre
            dr = (ticks[1] - self._ticks[1]) / c.ticks_per_metre
            self._ticks = ticks
            ds = (dl + dr) / 2
            dyaw = (dr - dl) / tw
            p = self._odom
            mid = p.yaw + dyaw / 2
            self._odom = Pose2D(p.x + ds * math.cos(mid), p.y + ds * math.sin(mid),
                                math.atan2(math.sin(p.yaw + dyaw), math.cos(p.yaw + dyaw)))
            period = 1.0 / c.rate_hz
            out += self._send(stamp, [WheelOdometry(Header(stamp, c.frame_id), self._odom, ds / period, dyaw / period,
                                                    ticks[0], ticks[1])])
        return out


class FakeEnv(_SimFake):
    """Simulated environment board: gas (CH4, CO, H2S, O2), temperature, humidity, water level."""

    name: ClassVar[str] = "fake-env"

    class Config(_SimFake.Config):
        rate_hz: float = Field(1.0, gt=0)
        gas_noise: float = Field(0.02, ge=0, description="relative noise of the gas readings")
        temperature_noise_c: float = Field(0.1, ge=0)
        humidity_noise: float = Field(0.5, ge=0, description="%RH")
        water_noise_m: float = Field(0.002, ge=0)
        sensor_height: float = Field(0.2, ge=0, description="air intake above the floor (m)")
        frame_id: str = "base_link"

    config: Config

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        scene = self.sim.scene
        out: list[Message] = []
        for stamp in self._due(c.rate_hz, until):
            s = self.sim.state_at(stamp)
            header = Header(stamp, c.frame_id)
            gas = gas_at(scene, s.x, s.y)
            group: list[Message] = []
            for species in GasSpecies:
                value = gas[species.value] * (1 + c.gas_noise * self.rng.standard_normal())
                group.append(GasReading(header, species, max(0.0, float(value)), GAS_UNITS[species]))
            temp = float(temperature_at(scene, np.array([s.x, s.y, s.z + c.sensor_height])))
            group.append(TemperatureReading(header, temp + c.temperature_noise_c * float(self.rng.standard_normal())))
            hum = humidity_at(scene, s.x, s.y) + c.humidity_noise * float(self.rng.standard_normal())
            group.append(HumidityReading(header, float(min(100.0, max(0.0, hum)))))
            water = s.water + c.water_noise_m * float(self.rng.standard_normal()) if s.water > 0 else 0.0
            group.append(WaterLevelReading(header, max(0.0, float(water))))
            out += self._send(stamp, group)
        return out


class FakeIr(_SimFake):
    """Simulated thermal camera: surface temperatures (deg C, 32FC1) of what the camera sees."""

    name: ClassVar[str] = "fake-ir"

    class Config(_SimFake.Config):
        rate_hz: float = Field(2.0, gt=0)
        width: int = Field(160, ge=4)
        height: int = Field(120, ge=4)
        hfov_deg: float = Field(57.0, gt=0, lt=180)
        vfov_deg: float = Field(44.0, gt=0, lt=180)
        noise_c: float = Field(0.1, ge=0, description="NETD-like pixel noise, deg C")
        range_max: float = Field(10.0, gt=0)
        mount: str = "ir"
        frame_id: str = "camera_ir"

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        c = self.config
        self.intrinsics = CameraIntrinsics.from_fov(c.width, c.height, c.hfov_deg, c.vfov_deg)
        self.noise = NoiseTable(self.rng, max(1 << 18, 4 * c.width * c.height))

    def read(self, until: float) -> Sequence[Message]:
        c = self.config
        mount = self.context.robot.mount(c.mount).transform()
        out: list[Message] = []
        for stamp in self._due(c.rate_hz, until):
            state = self.sim.state_at(stamp)
            depth, _, pos, rot = depth_image(self.sim.scene, self.sim.body_pose(state), mount, self.intrinsics, stamp,
                                             far=c.range_max)
            pts = backproject(depth, self.intrinsics, pos, rot)
            temp = temperature_at(self.sim.scene, np.nan_to_num(pts, nan=0.0))
            temp = np.where(np.isfinite(depth), temp, self.sim.world.temperature.ambient_c)
            temp = temp + c.noise_c * self.noise.normal(temp.size).reshape(temp.shape)
            out += self._send(stamp, [Image(Header(stamp, c.frame_id), temp.astype(np.float32), "32FC1")])
        return out


PLUGINS = [TrenchSim, FakeLidar, FakeDepth, FakeImu, FakeChassis, FakeEnv, FakeIr]
