"""Test devices: the loopback corridor with one scripted box obstacle, and a closed-loop driver."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.messages import LaserScan, Pose2D
from trenchbot.core.profile import validate_profile
from trenchbot.core.registry import PluginRegistry
from trenchbot.core.runtime import Runtime
from trenchbot.plugins.controllers.geometry import to_body
from trenchbot.plugins.controllers.safety import rectangle_distance
from trenchbot.plugins.sensors.loopback import LoopbackChassis, LoopbackLidar


class ObstacleLidar(LoopbackLidar):
    """The loopback corridor plus one axis-aligned box that moves at constant velocity between two times."""

    name: ClassVar[str] = "obstacle-lidar"

    class Config(LoopbackLidar.Config):
        box: tuple[float, float, float, float] = Field((4.0, -0.3, 0.15, 0.15), description="cx, cy, half x, half y")
        velocity: tuple[float, float] = (0.0, 0.0)
        moves: tuple[float, float] = Field((0.0, 0.0), description="moves between these times, s")

    config: Config

    def box_at(self, t: float) -> tuple[float, float, float, float]:
        cx, cy, hx, hy = self.config.box
        t0, t1 = self.config.moves
        dt = min(max(t, t0), t1) - t0
        return cx + self.config.velocity[0] * dt, cy + self.config.velocity[1] * dt, hx, hy

    def scan(self, stamp: float) -> LaserScan:
        scan = super().scan(stamp)
        scan.ranges[np.isnan(scan.ranges)] = np.inf  # no return within range (REP 117); this lidar has no dropouts
        pose, _ = self.chassis_pose()
        cx, cy, hx, hy = self.box_at(stamp)
        angles = scan.angles + pose.yaw
        dx, dy = np.cos(angles), np.sin(angles)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx1, tx2 = (cx - hx - pose.x) / dx, (cx + hx - pose.x) / dx
            ty1, ty2 = (cy - hy - pose.y) / dy, (cy + hy - pose.y) / dy
        t_near = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
        t_far = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
        hit = (t_far >= t_near) & (t_near > 0)
        ranges = scan.ranges.astype(np.float64)
        box_r = np.where(hit, t_near, np.inf)
        ranges = np.where(np.isfinite(ranges), np.minimum(ranges, box_r), np.where(hit, box_r, ranges))
        scan.ranges = ranges.astype(np.float32)
        return scan


_REGISTRY: PluginRegistry | None = None


def registry() -> PluginRegistry:
    """The installed plugins plus the test lidar, built once per test session (loading them takes seconds)."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = PluginRegistry()
        _REGISTRY.register_classes(ObstacleLidar, name="test-obstacle-lidar", distribution="test")
    return _REGISTRY


def nav_profile(fusion: str, *, goal: float = 8.0, box: tuple[float, float, float, float] = (4.0, -0.3, 0.15, 0.15),
                velocity: tuple[float, float] = (0.0, 0.0), moves: tuple[float, float] = (0.0, 0.0),
                duration: float = 80.0, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    profile: dict[str, Any] = {
        "name": f"nav-{fusion}",
        "clock": "simulated",
        "seed": 3,
        "devices": {
            "chassis": {"type": "loopback-chassis"},
            "lidar": {"type": "obstacle-lidar", "params": {"box": list(box), "velocity": list(velocity),
                                                             "moves": list(moves)}},
        },
        "chassis": "chassis",
        "slam": {"type": "dead-reckoning", "params": {"map_every": 5}},
        "planner": {"type": "astar", "params": {"unknown": "free", "cost_weight": 2.0, "inscribed_radius": 0.2}},
        "controllers": {"tracker": {"type": "pid-tracker"}, "dwa": {"type": "dwa"}},
        "fusion": {"type": fusion, "params": {"goal": [goal, 0.0]}},
        "mission": {"duration_s": duration},
    }
    for key, value in (extra or {}).items():
        profile[key] = value
    return profile


def run_mission(profile: dict[str, Any], out: Path | None = None) -> tuple[Runtime, dict[str, Any], dict[str, float]]:
    """Run until the fusion policy finishes; returns the runtime, its summary and ground-truth figures."""
    reg = registry()
    prof = validate_profile(profile, registry=reg)
    runtime = Runtime(prof, registry=reg, output_dir=out)
    truth = {"min_clearance": math.inf, "travelled": 0.0}
    last: list[Pose2D] = []

    def watch(_elapsed: float, _total: float) -> None:
        chassis = runtime.instances["chassis"]
        lidar = runtime.instances["lidar"]
        assert isinstance(chassis, LoopbackChassis) and isinstance(lidar, ObstacleLidar)
        pose = chassis.pose
        cx, cy, hx, hy = lidar.box_at(runtime.clock.now())
        corners = np.array([[cx + sx * hx, cy + sy * hy] for sx in np.linspace(-1, 1, 13) for sy in (-1, 1)]
                           + [[cx + sx * hx, cy + sy * hy] for sy in np.linspace(-1, 1, 13) for sx in (-1, 1)])
        d = float(rectangle_distance(to_body(corners, pose), 0.25, 0.15).min())
        walls = 0.6 - (abs(pose.y) + 0.25 * abs(math.sin(pose.yaw)) + 0.15 * abs(math.cos(pose.yaw)))
        truth["min_clearance"] = min(truth["min_clearance"], d, walls)
        if last:
            truth["travelled"] += pose.distance_to(last[0])
        last[:] = [pose]
        if getattr(runtime.fusion, "finished", False):
            runtime.request_stop()

    summary = runtime.run(progress=watch).as_dict()
    return runtime, summary, truth
