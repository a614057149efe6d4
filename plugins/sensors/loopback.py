"""Loopback devices: the smallest world that closes the loop (Nav2's loopback sim, gpiozero's mocks).

A straight, endless corridor of fixed width along +x. ``loopback-chassis`` integrates the track
commands it is sent into a pose (ideal, slip-free) and reports wheel odometry; ``loopback-lidar``
and ``loopback-imu`` measure the corridor from that pose. They need no simulator, run in
microseconds, and record what they were told, so tests can assert on it. For a faithful trench,
use the simulator's fake devices (``trenchbot.sim``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.context import RuntimeContext
from trenchbot.core.kinds import Actuator, Device
from trenchbot.core.messages import (
    Header,
    ImuSample,
    LaserScan,
    Message,
    Pose2D,
    TrackCommand,
    WheelOdometry,
)
from trenchbot.core.plugin import PluginConfig

GRAVITY = 9.80665


class LoopbackChassis(Actuator):
    """Ideal tracked base: integrates track commands into a pose and reports wheel odometry."""

    name: ClassVar[str] = "loopback-chassis"

    class Config(PluginConfig):
        rate_hz: float = Field(50.0, gt=0, description="odometry rate")
        start: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="x, y, yaw at start")

    config: Config

    def on_configure(self) -> None:
        x, y, yaw = self.config.start
        self.pose = Pose2D(x, y, yaw)
        self.command = TrackCommand(0.0, 0.0, 0.0)
        self.commands: list[TrackCommand] = []
        self.stops = 0
        self._t = 0.0
        self._next = 0.0

    def send(self, command: TrackCommand) -> None:
        self.command = command
        self.commands.append(command)

    def stop(self) -> None:
        self.stops += 1
        self.command = TrackCommand.stop(self._t)

    def velocity(self) -> tuple[float, float]:
        v = (self.command.left + self.command.right) / 2
        w = (self.command.right - self.command.left) / self.context.robot.track_width
        return v, w

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        period = 1.0 / self.config.rate_hz
        while self._next <= until + 1e-12:
            self._integrate(self._next)
            v, w = self.velocity()
            out.append(WheelOdometry(Header(self._next, "odom"), self.pose, v, w))
            self._next += period
        return out

    def _integrate(self, t: float) -> None:
        dt = t - self._t
        if dt <= 0:
            return
        v, w = self.velocity()
        p = self.pose
        yaw_mid = p.yaw + w * dt / 2
        self.pose = Pose2D(p.x + v * dt * math.cos(yaw_mid), p.y + v * dt * math.sin(yaw_mid), p.yaw + w * dt)
        self._t = t


class _LoopbackSensor(Device):
    @classmethod
    def contract_setup(cls, context: RuntimeContext) -> dict[str, Any]:
        """Contract tests: a loopback chassis as the peer this sensor measures from."""
        context.instances["chassis"] = LoopbackChassis({}, context=context, instance_id="chassis")
        return {"chassis": "chassis"}

    def chassis_pose(self) -> tuple[Pose2D, float]:
        chassis_id = getattr(self.config, "chassis", None)
        if not chassis_id:
            return Pose2D(), 0.0
        chassis = self.context.instance(chassis_id, LoopbackChassis)
        return chassis.pose, chassis.velocity()[1]


class LoopbackLidar(_LoopbackSensor):
    """720-beam scan of a straight corridor of fixed width, measured from the loopback chassis pose."""

    name: ClassVar[str] = "loopback-lidar"

    class Config(PluginConfig):
        chassis: str | None = Field("chassis", description="instance id of the loopback chassis, or null")
        rate_hz: float = Field(10.0, gt=0)
        beams: int = Field(720, gt=3)
        corridor_width: float = Field(1.2, gt=0)
        range_min: float = Field(0.15, ge=0)
        range_max: float = Field(12.0, gt=0)
        noise_m: float = Field(0.01, ge=0)

    config: Config

    def on_configure(self) -> None:
        self.rng = self.context.rng(self.instance_id)
        self._next = 1.0 / self.config.rate_hz
        self.scans = 0

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        while self._next <= until + 1e-12:
            out.append(self.scan(self._next))
            self._next += 1.0 / self.config.rate_hz
        return out

    def scan(self, stamp: float) -> LaserScan:
        c = self.config
        pose, _ = self.chassis_pose()
        inc = 2 * math.pi / c.beams
        angles = -math.pi + np.arange(c.beams) * inc
        world = angles + pose.yaw
        sin = np.sin(world)
        half = c.corridor_width / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            to_left = np.where(sin > 1e-9, (half - pose.y) / sin, np.inf)
            to_right = np.where(sin < -1e-9, (-half - pose.y) / sin, np.inf)
        ranges = np.minimum(to_left, to_right)
        ranges = ranges + self.rng.normal(0.0, c.noise_m, c.beams)
        ranges[(ranges > c.range_max) | (ranges < c.range_min)] = np.nan
        self.scans += 1
        return LaserScan(
            Header(stamp, "laser"),
            angle_min=-math.pi,
            angle_max=-math.pi + (c.beams - 1) * inc,
            angle_increment=inc,
            time_increment=1.0 / c.rate_hz / c.beams,
            scan_time=1.0 / c.rate_hz,
            range_min=c.range_min,
            range_max=c.range_max,
            ranges=ranges.astype(np.float32),
        )


class LoopbackImu(_LoopbackSensor):
    """Level IMU on the loopback chassis: gravity plus noise, yaw rate from the chassis."""

    name: ClassVar[str] = "loopback-imu"

    class Config(PluginConfig):
        chassis: str | None = "chassis"
        rate_hz: float = Field(200.0, gt=0)
        gyro_noise: float = Field(0.002, ge=0, description="rad/s, 1 sigma")
        accel_noise: float = Field(0.02, ge=0, description="m/s^2, 1 sigma")

    config: Config

    def on_configure(self) -> None:
        self.rng = self.context.rng(self.instance_id)
        self._next = 1.0 / self.config.rate_hz

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        c = self.config
        while self._next <= until + 1e-12:
            _, yaw_rate = self.chassis_pose()
            g = self.rng.normal(0.0, c.gyro_noise, 3)
            a = self.rng.normal(0.0, c.accel_noise, 3)
            out.append(
                ImuSample(
                    Header(self._next, "imu"),
                    angular_velocity=(float(g[0]), float(g[1]), float(yaw_rate + g[2])),
                    linear_acceleration=(float(a[0]), float(a[1]), float(GRAVITY + a[2])),
                )
            )
            self._next += 1.0 / c.rate_hz
        return out


PLUGINS = [LoopbackChassis, LoopbackLidar, LoopbackImu]
