"""Record a simulated run to a ROS 2 bag: a scripted driver on ground truth follows the trench
centre line while every fake sensor streams (``trenchbot sim record``).

The driver is pure pursuit on the main channel's centre line (look-ahead 0.6 m) at a constant
speed; it reads the simulator's ground truth, which is allowed for a *scripted* driver because no
algorithm under test is involved. The bag holds every sensor stream and the ground truth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.kinds import Device
from trenchbot.core.messages import Message, TrackCommand, VelocityCommand, stamp_of
from trenchbot.core.profile import RobotSpec
from trenchbot.sim.devices import FakeChassis, FakeDepth, FakeEnv, FakeImu, FakeIr, FakeLidar, TrenchSim
from trenchbot.sim.rosbag import BagRecorder
from trenchbot.sim.simulator import Simulation


@dataclass
class CentreLineDriver:
    """Pure pursuit along the main centre line on ground truth, stopping near the far end."""

    sim: Simulation
    speed: float = 0.2
    lookahead: float = 0.6
    max_turn_rate: float = 0.6
    stop_margin: float = 0.8
    done: bool = False

    def command(self, t: float) -> VelocityCommand:
        s = self.sim.state
        main = self.sim.scene.main
        d2 = (main.points[:, 0] - s.x) ** 2 + (main.points[:, 1] - s.y) ** 2
        i = int(np.argmin(d2))
        along = main.s[i]
        if along >= main.length - self.stop_margin:
            self.done = True
            return VelocityCommand(t, 0.0, 0.0)
        target_s = min(main.length, along + self.lookahead)
        tx, ty = main.to_world(target_s, 0.0)
        dx, dy = tx - s.x, ty - s.y
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        lx, ly = c * dx + sn * dy, -sn * dx + c * dy
        curvature = 2 * ly / max(1e-6, lx * lx + ly * ly)
        w = float(np.clip(self.speed * curvature, -self.max_turn_rate, self.max_turn_rate))
        return VelocityCommand(t, self.speed, w)


@dataclass
class RecordResult:
    path: Path
    sim_time_s: float
    wall_time_s: float
    counts: dict[str, int]
    stats: dict[str, Any]
    distance_m: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "bag": str(self.path),
            "sim_time_s": self.sim_time_s,
            "wall_time_s": round(self.wall_time_s, 3),
            "realtime_factor": round(self.sim_time_s / self.wall_time_s, 2) if self.wall_time_s > 0 else None,
            "distance_m": round(self.distance_m, 3),
            "messages": self.counts,
            "sim": self.stats,
            **self.extra,
        }


def build_devices(
    world: str,
    *,
    seed: int = 0,
    robot: RobotSpec | None = None,
    depth_rate: float = 30.0,
    depth_size: tuple[int, int] = (240, 320),
    lidar_rate: float = 10.0,
    with_ir: bool = True,
    with_env: bool = True,
    start: tuple[float, float, float] | None = None,
) -> tuple[RuntimeContext, TrenchSim, FakeChassis, list[tuple[str, Device]]]:
    """A run context with the simulator and every fake, configured and active."""
    context = RuntimeContext(seed=seed, robot=robot or RobotSpec())
    sim = TrenchSim({"world": world, "start": start}, context=context, instance_id="sim")
    context.instances["sim"] = sim
    devices: list[tuple[str, Device]] = [("sim", sim)]
    chassis = FakeChassis({}, context=context, instance_id="chassis")
    devices.append(("chassis", chassis))
    devices.append(("lidar", FakeLidar({"rate_hz": lidar_rate}, context=context, instance_id="lidar")))
    devices.append(("depth", FakeDepth({"rate_hz": depth_rate, "height": depth_size[0], "width": depth_size[1]},
                                       context=context, instance_id="depth")))
    devices.append(("imu", FakeImu({}, context=context, instance_id="imu")))
    if with_env:
        devices.append(("env", FakeEnv({}, context=context, instance_id="env")))
    if with_ir:
        devices.append(("ir", FakeIr({}, context=context, instance_id="ir")))
    for iid, device in devices:
        context.instances[iid] = device
    for _, device in devices:
        device.configure()
    for _, device in devices:
        device.activate()
    return context, sim, chassis, devices


def record(
    world: str,
    duration: float,
    out: str | Path,
    *,
    speed: float = 0.2,
    seed: int = 0,
    depth_rate: float = 30.0,
    control_rate: float = 10.0,
    storage: str = "mcap",
    robot: RobotSpec | None = None,
    with_ir: bool = True,
    with_env: bool = True,
) -> RecordResult:
    """Drive the centre line for ``duration`` s of simulated time and write every stream to ``out``."""
    if duration <= 0:
        raise ConfigError(f"duration must be positive, got {duration}", key_path="duration")
    if speed <= 0:
        raise ConfigError(f"speed must be positive, got {speed}", key_path="speed")
    if depth_rate <= 0:
        raise ConfigError(f"depth rate must be positive, got {depth_rate}", key_path="depth_rate")
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    _, sim_dev, chassis, devices = build_devices(world, seed=seed, robot=robot, depth_rate=depth_rate,
                                                 with_ir=with_ir, with_env=with_env)
    robot = sim_dev.context.robot
    driver = CentreLineDriver(sim_dev.sim, speed=speed)
    n_ticks = math.ceil(duration * control_rate - 1e-9)
    with BagRecorder(out, storage=storage) as bag:
        try:
            for tick in range(1, n_ticks + 1):
                t = min(duration, tick / control_rate)
                batch: list[tuple[float, int, str, Message]] = []
                for order, (iid, device) in enumerate(devices):
                    for message in device.read(t):
                        batch.append((stamp_of(message), order, iid, message))
                batch.sort(key=lambda item: (item[0], item[1]))
                for _, _, iid, message in batch:
                    bag.write(message, iid)
                chassis.send(TrackCommand.from_velocity(driver.command(t), robot.track_width))
        finally:
            chassis.stop()
            for _, device in reversed(devices):
                device.close()
        counts = dict(bag.counts)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return RecordResult(Path(out), duration, wall, counts, sim_dev.sim.stats.as_dict(), sim_dev.sim.stats.distance_m,
                        extra={"cpu_time_s": round(cpu, 3)})
