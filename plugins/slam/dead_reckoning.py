"""Dead reckoning: the pose is the wheel odometry, the map is every scan drawn at that pose.

The floor every SLAM method must beat; also what the adaptive SLAM falls back on while degraded.
"""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import Field
from trenchbot.core.kinds import Slam
from trenchbot.core.messages import (
    FusedScan,
    Header,
    LaserScan,
    OccupancyGrid,
    Pose2D,
    PoseStamped,
    WheelOdometry,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.slam.grid_map import LogOddsGrid


class DeadReckoning(Slam):
    """Pose from wheel odometry alone; scans only draw the map."""

    name: ClassVar[str] = "dead-reckoning"

    class Config(PluginConfig):
        resolution: float = Field(0.05, gt=0, description="map cell size, m")
        map_every: int = Field(1, ge=1, description="draw every n-th scan into the map")

    config: Config

    def on_configure(self) -> None:
        self._odom: WheelOdometry | None = None
        self._origin: Pose2D | None = None
        self._trajectory: list[PoseStamped] = []
        self._grid = LogOddsGrid(self.config.resolution)
        self._lidar = self.context.robot.mount("lidar").transform()

    def add_odometry(self, odometry: WheelOdometry) -> None:
        if self._origin is None:
            self._origin = odometry.pose
        self._odom = odometry

    def current(self) -> Pose2D:
        if self._odom is None or self._origin is None:
            return Pose2D()
        return self._origin.between(self._odom.pose)

    def add_scan(self, scan: LaserScan | FusedScan) -> PoseStamped:
        laser = scan.for_registration().scan if isinstance(scan, FusedScan) else scan
        pose = PoseStamped(Header(laser.header.stamp, "map"), self.current())
        if len(self._trajectory) % self.config.map_every == 0:
            sensor = pose.pose.compose(Pose2D(self._lidar.x, self._lidar.y, self._lidar.attitude.yaw))
            self._grid.insert_scan(sensor, laser)
        self._trajectory.append(pose)
        return pose

    def pose(self) -> PoseStamped | None:
        return self._trajectory[-1] if self._trajectory else None

    def map(self) -> OccupancyGrid:
        return self._grid.to_occupancy_grid()

    def trajectory(self) -> list[PoseStamped]:
        return list(self._trajectory)

    def metrics(self) -> dict[str, Any]:
        return {"scans": len(self._trajectory), "keyframes": 0, "failures": 0}


PLUGINS = [DeadReckoning]
