"""The paper's SLAM (``adaptive``) and its fixed-keyframe ablation (``fixed-keyframe``).

Both run :class:`~trenchbot.plugins.slam.engine.GraphSlamEngine`; they differ only in the keyframe
policy. ``adaptive``: tilt test (AAE < theta from the IMU attitude) and ATE_trans > tau from
registration, K consecutive failures -> degraded. ``fixed-keyframe``: a keyframe every ``tau_m``
of odometry, every scan registered whatever its tilt (the paper without its adaptive selection).

Both also report themselves degraded while scans have stopped coming: no scan for ``silent_scans_k``
scan periods (the median interval of the last scans), the time being the latest IMU / odometry stamp
or the run clock, whichever is later. Each such spell is logged and counted (``silent_spells``) as the
IMU / odometry stamps show it begin.
"""

from __future__ import annotations

import collections
import itertools
import logging
import statistics
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field
from trenchbot.core.kinds import Slam
from trenchbot.core.messages import (
    AttitudeEstimate,
    FusedScan,
    Header,
    ImuSample,
    LaserScan,
    Message,
    OccupancyGrid,
    PoseStamped,
    WheelOdometry,
)
from trenchbot.plugins.slam.engine import EngineConfig, GraphSlamEngine
from trenchbot.plugins.slam.geometry import to_pose

log = logging.getLogger("trenchbot.slam")


class _GraphSlam(Slam):
    """Shared plumbing of the keyframe graph SLAM plugins."""

    Config: ClassVar[type[EngineConfig]] = EngineConfig
    config: EngineConfig

    def on_configure(self) -> None:
        mount = self.context.robot.mount("lidar").transform()
        offset = np.array([mount.x, mount.y, mount.attitude.yaw])
        self.engine = GraphSlamEngine(self.config, lidar_offset=offset, lidar_height=max(mount.z, 0.01))
        self._poses: list[PoseStamped] = []
        self._map: OccupancyGrid | None = None
        self._map_version = -1
        self._finished = False
        self.rejected_scans = 0
        self._scan_stamps: collections.deque[float] = collections.deque(maxlen=9)
        self._scan_period: float | None = None
        self._latest_other = float("-inf")  # latest IMU / odometry stamp
        self._silent = False
        self.silent_spells = 0

    def _saw_scan(self, stamp: float) -> None:
        self._scan_stamps.append(stamp)
        gaps = [b - a for a, b in itertools.pairwise(self._scan_stamps) if b > a]
        self._scan_period = statistics.median(gaps) if gaps else None
        if self._silent:
            self._silent = False
            log.info("%s: scans again at t = %.2f s", self.instance_id, stamp)

    def scans_silent(self) -> bool:
        """True while no scan has come for ``silent_scans_k`` scan periods."""
        if self._scan_period is None or not self._scan_stamps:
            return False
        now = max(self._latest_other, self.context.clock.now())
        silent = now - self._scan_stamps[-1] > self.config.silent_scans_k * self._scan_period + 1e-9
        if silent and not self._silent:
            self.silent_spells += 1
            log.warning("%s: no scan for %.2f s (%d scan periods): degraded until scans come back",
                        self.instance_id, now - self._scan_stamps[-1], self.config.silent_scans_k)
        self._silent = silent
        return silent

    def add_scan(self, scan: LaserScan | FusedScan) -> PoseStamped:
        if isinstance(scan, FusedScan):
            scan = scan.for_registration()
        laser = scan.scan if isinstance(scan, FusedScan) else scan
        pose = self.engine.add_scan(laser, scan.source if isinstance(scan, FusedScan) else None)
        stamped = PoseStamped(Header(laser.header.stamp, "map"), to_pose(pose))
        self._poses.append(stamped)
        self._saw_scan(laser.header.stamp)
        self._finished = False
        return stamped

    def add_imu(self, sample: ImuSample) -> None:
        self._latest_other = max(self._latest_other, sample.header.stamp)
        self.scans_silent()  # logs and counts a silent spell as it begins
        self.engine.add_imu(sample)

    def add_odometry(self, odometry: WheelOdometry) -> None:
        self._latest_other = max(self._latest_other, odometry.header.stamp)
        self.scans_silent()  # logs and counts a silent spell as it begins
        self.engine.add_odometry(odometry)

    def add_message(self, message: Message) -> None:
        if isinstance(message, AttitudeEstimate):
            self.engine.add_attitude(message)

    def finish(self) -> None:
        """Final optimisation over every keyframe; idempotent until new scans arrive."""
        if not self._finished:
            self.engine.finish()
            self._finished = True

    def on_deactivate(self) -> None:
        self.finish()

    def pose(self) -> PoseStamped | None:
        return self._poses[-1] if self._poses else None

    def trajectory(self) -> list[PoseStamped]:
        traj = self.engine.trajectory()
        return [PoseStamped(Header(float(t), "map"), to_pose(p)) for t, p in zip(self.engine.stamps(), traj,
                                                                                    strict=True)]

    def map(self) -> OccupancyGrid:
        version = (len(self.engine.keyframes), self.engine.stats.optimizations, self._finished)
        if self._map is None or version != self._map_version:
            if not self.engine.keyframes:
                from trenchbot.plugins.slam.grid_map import LogOddsGrid

                self._map = LogOddsGrid(self.config.map_resolution).to_occupancy_grid()
            else:
                self._map = self.engine.build_map().to_occupancy_grid()
            self._map_version = version  # type: ignore[assignment]
        return self._map

    def metrics(self) -> dict[str, Any]:
        out = self.engine.metrics()
        out["method"] = self.name
        out["silent_spells"] = self.silent_spells
        return out

    def degraded(self) -> bool:
        """Scans do not register (the engine's K failures) or have stopped coming (``silent_scans_k`` periods)."""
        silent = self.scans_silent()
        return self.engine.degraded or silent


class AdaptiveSlam(_GraphSlam):
    """The paper's SLAM: adaptive keyframes (AAE/ATE_trans/K), LIDAR/IMU/odometry pose graph, loop closure."""

    name: ClassVar[str] = "adaptive"

    class Config(EngineConfig):
        policy: Literal["adaptive", "fixed"] = Field("adaptive", description="keyframe policy")


class FixedKeyframeSlam(_GraphSlam):
    """The paper's SLAM without adaptive selection: a keyframe every tau_m of odometry, no tilt test."""

    name: ClassVar[str] = "fixed-keyframe"

    class Config(EngineConfig):
        policy: Literal["adaptive", "fixed"] = Field("fixed", description="keyframe policy")


PLUGINS = [AdaptiveSlam, FixedKeyframeSlam]
