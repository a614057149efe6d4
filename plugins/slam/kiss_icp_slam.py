"""KISS-ICP (Vizzo et al., RA-L 2023) on 2D scans, as a baseline SLAM plugin (``kiss-icp``).

Scans go in as z = 0 point clouds; wheel odometry, when present, is written into
``last_delta`` before each frame as the motion prior (without it KISS-ICP stands still in
featureless corridors; ../shared/docs/reference/hardware.md section 5). The config follows the
tuned values of that section (voxel 0.05 m, initial threshold 0.3, min motion 0.01). KISS-ICP is an
odometry: no loop closure, no IMU. The map is the scans drawn at the estimated poses every
``map_every_m`` of travel.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.errors import SlamError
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
from trenchbot.plugins.slam.geometry import between, compose
from trenchbot.plugins.slam.grid_map import LogOddsGrid
from trenchbot.plugins.slam.scan_matching import scan_points


def _se2_to_4x4(p: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    c, s = math.cos(p[2]), math.sin(p[2])
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = p[:2]
    return m


def _4x4_to_se2(m: np.ndarray) -> np.ndarray:
    return np.array([m[0, 3], m[1, 3], math.atan2(m[1, 0], m[0, 0])])


class KissIcpSlam(Slam):
    """KISS-ICP odometry on 2D scans (z = 0), wheel odometry as its motion prior; no loop closure."""

    name: ClassVar[str] = "kiss-icp"

    class Config(PluginConfig):
        voxel_size: float = Field(0.05, gt=0, description="m")
        min_range: float = Field(0.15, ge=0)
        max_range: float = Field(30.0, gt=0)
        initial_threshold: float = Field(0.3, gt=0)
        min_motion_th: float = Field(0.01, ge=0)
        fixed_threshold: float | None = Field(None, gt=0)
        max_points_per_voxel: int = Field(20, ge=1)
        odometry_prior: bool = Field(True, description="write the wheel-odometry increment into last_delta")
        map_resolution: float = Field(0.05, gt=0)
        map_every_m: float = Field(0.2, gt=0)
        map_max_range: float = Field(20.0, gt=0)

    config: Config

    def on_configure(self) -> None:
        try:
            from kiss_icp.config import load_config
            from kiss_icp.kiss_icp import KissICP
        except ImportError as exc:  # an optional extra
            raise SlamError(f"kiss-icp is not installed (pip install kiss-icp): {exc}") from None
        c = self.config
        cfg = load_config(None)
        cfg.data.max_range = c.max_range
        cfg.data.min_range = c.min_range
        cfg.data.deskew = False
        cfg.mapping.voxel_size = c.voxel_size
        cfg.mapping.max_points_per_voxel = c.max_points_per_voxel
        cfg.adaptive_threshold.initial_threshold = c.initial_threshold
        cfg.adaptive_threshold.min_motion_th = c.min_motion_th
        cfg.adaptive_threshold.fixed_threshold = c.fixed_threshold
        cfg.registration.max_num_threads = 1
        self._odometry = KissICP(cfg)
        mount = self.context.robot.mount("lidar").transform()
        self._lidar = np.array([mount.x, mount.y, mount.attitude.yaw])
        self._poses: list[PoseStamped] = []
        self._odom_last: np.ndarray | None = None
        self._odom_now: np.ndarray | None = None
        self._grid = LogOddsGrid(c.map_resolution, max_hit_range=c.map_max_range)
        self._last_mapped: np.ndarray | None = None
        self._empty = 0

    def add_odometry(self, odometry: WheelOdometry) -> None:
        p = odometry.pose
        if all(math.isfinite(v) for v in (p.x, p.y, p.yaw)):
            self._odom_now = np.array([p.x, p.y, p.yaw])

    def add_scan(self, scan: LaserScan | FusedScan) -> PoseStamped:
        laser = scan.for_registration().scan if isinstance(scan, FusedScan) else scan
        pts2 = scan_points(laser, min_range=self.config.min_range, max_range=self.config.max_range)
        if np.any(self._lidar):
            c, s = math.cos(self._lidar[2]), math.sin(self._lidar[2])
            pts2 = pts2 @ np.array([[c, s], [-s, c]]) + self._lidar[:2]
        if self.config.odometry_prior and self._odom_now is not None and self._odom_last is not None:
            self._odometry.last_delta = _se2_to_4x4(between(self._odom_last, self._odom_now))
        if self._odom_now is not None:
            self._odom_last = self._odom_now.copy()
        if pts2.shape[0] < 3:
            self._empty += 1  # nothing to register: carry the prior
            self._odometry.last_pose = self._odometry.last_pose @ self._odometry.last_delta
        else:
            frame = np.column_stack((pts2, np.zeros(pts2.shape[0])))
            self._odometry.register_frame(frame, np.array([]))
        pose = _4x4_to_se2(self._odometry.last_pose)
        stamped = PoseStamped(Header(laser.header.stamp, "map"), Pose2D(*pose))
        self._poses.append(stamped)
        if self._last_mapped is None or np.hypot(*between(self._last_mapped, pose)[:2]) >= self.config.map_every_m:
            sensor = compose(pose, self._lidar)
            self._grid.insert_scan(Pose2D(*sensor), laser)
            self._last_mapped = pose
        return stamped

    def pose(self) -> PoseStamped | None:
        return self._poses[-1] if self._poses else None

    def map(self) -> OccupancyGrid:
        return self._grid.to_occupancy_grid()

    def trajectory(self) -> list[PoseStamped]:
        return list(self._poses)

    def metrics(self) -> dict[str, Any]:
        return {"method": self.name, "scans": len(self._poses), "keyframes": 0, "failures": self._empty,
                "loop_closures": 0, "empty_scans": self._empty}


PLUGINS = [KissIcpSlam]
