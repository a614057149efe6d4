"""Message routing: perception stages by `inputs`, SLAM gets fused scans when a stage makes them."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from trenchbot.core.kinds import Perception, Slam
from trenchbot.core.messages import FusedScan, Header, LaserScan, OccupancyGrid, Pose2D, PoseStamped


class Doubler(Perception):
    """Wraps every LIDAR scan as a fused scan with all slots from the LIDAR."""

    name: ClassVar[str] = "to-fused"
    inputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    outputs: ClassVar[tuple[type, ...]] = (FusedScan,)

    def process(self, message):
        return [FusedScan(message, np.ones(message.ranges.size, dtype=np.uint8))]


class Counter(Slam):
    """Counts the scans it is given, by type."""

    name: ClassVar[str] = "scan-counter"

    def on_configure(self):
        self.seen: list[str] = []
        self.imu = 0

    def add_scan(self, scan):
        self.seen.append(type(scan).__name__)
        stamp = scan.scan.header.stamp if isinstance(scan, FusedScan) else scan.header.stamp
        return PoseStamped(Header(stamp, "map"), Pose2D())

    def add_imu(self, sample):
        self.imu += 1

    def pose(self):
        return None

    def map(self):
        return OccupancyGrid(0.1, Pose2D(), np.zeros((1, 1)))

    def trajectory(self):
        return []


def run(make_runtime, with_fusion: bool):
    profile = {
        "name": "routing",
        "devices": {"chassis": {"type": "loopback-chassis"}, "lidar": {"type": "loopback-lidar"},
                    "imu": {"type": "loopback-imu"}},
        "chassis": "chassis",
        "slam": {"type": "scan-counter"},
        "mission": {"duration_s": 1.0},
    }
    if with_fusion:
        profile["perception"] = {"fuse": {"type": "to-fused"}}
    runtime = make_runtime(profile)
    summary = runtime.run()
    assert summary.status == "completed", summary.error
    return runtime, summary


def test_slam_gets_raw_scans_without_fusion(register_plugin, make_runtime):
    register_plugin(Doubler, Counter)
    runtime, summary = run(make_runtime, with_fusion=False)
    slam = runtime.instances["slam"]
    assert slam.seen == ["LaserScan"] * 10
    assert slam.imu == 200
    assert summary.messages["slam"] == 10


def test_slam_gets_only_fused_scans_when_a_stage_fuses(register_plugin, make_runtime):
    register_plugin(Doubler, Counter)
    runtime, summary = run(make_runtime, with_fusion=True)
    assert runtime.instances["slam"].seen == ["FusedScan"] * 10
    assert summary.messages["fuse"] == 10


class Shifter(Perception):
    """Re-stamps LIDAR scans in another frame, as a de-skew stage would, and feeds SLAM."""

    name: ClassVar[str] = "re-frame"
    inputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    outputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    feeds_slam: ClassVar[bool] = True

    def process(self, message):
        if message.header.frame_id != "laser":
            return []
        return [LaserScan(Header(message.header.stamp, "laser_corrected"), message.angle_min, message.angle_max,
                          message.angle_increment, 0.0, 0.1, 0.1, 12.0, message.ranges)]


def test_slam_gets_scans_of_the_last_stage_that_feeds_it(register_plugin, make_runtime):
    register_plugin(Doubler, Counter, Shifter)
    profile = {
        "name": "routing",
        "devices": {"chassis": {"type": "loopback-chassis"}, "lidar": {"type": "loopback-lidar"}},
        "perception": {"shift": {"type": "re-frame"}},
        "slam": {"type": "scan-counter"},
        "mission": {"duration_s": 1.0},
    }
    runtime = make_runtime(profile)
    assert runtime.run().status == "completed"
    assert runtime.instances["slam"].seen == ["LaserScan"] * 10
    assert runtime.latest_scan.header.frame_id == "laser_corrected"


def test_ground_truth_reaches_observers_only(register_plugin, make_runtime):
    from trenchbot.core.kinds import Device, Observer
    from trenchbot.core.messages import GROUND_TRUTH_FRAME

    class Truth(Device):
        """Publishes a ground-truth pose every read."""

        name: ClassVar[str] = "truth"

        def read(self, until):
            return [PoseStamped(Header(until, GROUND_TRUTH_FRAME), Pose2D(1.0, 2.0))]

    class Spy(Observer):
        """Collects ground-truth poses."""

        name: ClassVar[str] = "spy"

        def on_configure(self):
            self.truth = 0

        def on_message(self, source, message):
            self.truth += source == "gt"

    class Everything(Counter):
        """Records every non-scan message it is handed."""

        name: ClassVar[str] = "everything"

        def add_message(self, message):
            self.seen.append(type(message).__name__)

    register_plugin(Truth, Spy, Everything)
    runtime = make_runtime({
        "name": "gt",
        "devices": {"gt": {"type": "truth"}},
        "slam": {"type": "everything"},
        "observers": {"spy": {"type": "spy"}},
        "mission": {"duration_s": 1.0},
    })
    assert runtime.run().status == "completed"
    assert runtime.instances["spy"].truth == 10
    assert runtime.instances["slam"].seen == []
