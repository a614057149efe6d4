"""Bag replay: the real ROS 1 bags (one with a damaged index), topic discovery and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import ImuSample, LaserScan, Pose2D, WheelOdometry
from trenchbot.plugins.sensors.replay.bag import ReplayBag, read_bag

from .bags import imu, laser, odometry, pose_stamped, write_bag
from .synthetic import cast, room_segments

CARTO = "cartographer_ros_b0-2014-07-21-12-42-53-tiny.bag"
SCAN_TOOLS = "scan_tools_laser_scan_matcher_demo.bag"


def test_cartographer_bag_multi_echo_laser_and_imu(shared_data: Path) -> None:
    contents = read_bag(shared_data / "rosbags" / CARTO)
    assert contents.topics == {"scan": "horizontal_laser_2d", "imu": "imu"}
    scans = [m for m in contents.messages if isinstance(m, LaserScan)]
    imus = [m for m in contents.messages if isinstance(m, ImuSample)]
    assert len(scans) == 222 and len(imus) == 1243
    assert scans[0].ranges.size == 1079 and scans[0].angle_min == pytest.approx(-2.3518, abs=1e-3)
    assert imus[0].orientation is None  # the bag has no orientation
    assert abs(np.mean([s.linear_acceleration[2] for s in imus]) - 9.8) < 0.2


def test_damaged_index_is_read_without_it_and_says_so(shared_data: Path) -> None:
    contents = read_bag(shared_data / "rosbags" / SCAN_TOOLS)
    stats = contents.stats.summary()
    assert stats["reader"].startswith("record scan without the index")
    scans = [m for m in contents.messages if isinstance(m, LaserScan)]
    assert len(scans) >= 355  # of 360: a damaged stretch loses at most a few
    assert stats["bytes_skipped_without_index"] > 0
    stamps = [s.header.stamp for s in scans]
    assert stamps == sorted(stamps)
    assert all(s.ranges.size == 681 for s in scans)


def test_a_bag_without_a_laser_names_its_topics(shared_data: Path) -> None:
    with pytest.raises(LogFormatError, match=r"no scan topic .*/imu/data_raw \[sensor_msgs/msg/Imu\]"):
        read_bag(shared_data / "rosbags" / "imu_tools_sparkfun_razor.bag")


def _synthetic(tmp_path: Path, *, two_lasers: bool = False, nan_scan: bool = False, backwards: bool = False) -> Path:
    segs = room_segments()
    msgs = []
    for k in range(20):
        t = 1.0 + 0.1 * k
        pose = Pose2D(1.0 + 0.05 * k, 0.0, 0.0)
        r = cast(pose, segs)
        if nan_scan and k == 5:
            r = np.full_like(r, np.nan)
        if nan_scan and k == 6:
            r[::2] = np.inf
        stamp = t - 0.5 if backwards and k == 10 else t
        msgs.append(("/scan", "sensor_msgs/msg/LaserScan", t, laser(stamp, r)))
        if two_lasers:
            msgs.append(("/scan_rear", "sensor_msgs/msg/LaserScan", t, laser(t, r)))
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t, odometry(t, pose.x, pose.y, pose.yaw)))
        msgs.append(("/ground_truth/pose", "geometry_msgs/msg/PoseStamped", t, pose_stamped(t, pose.x, pose.y, 0.0)))
        for j in range(5):
            msgs.append(("/imu", "sensor_msgs/msg/Imu", t + 0.02 * j, imu(t + 0.02 * j)))
    return write_bag(tmp_path / "bag", msgs)


def test_ros2_bag_topics_are_found_and_ground_truth_is_kept_aside(tmp_path: Path) -> None:
    contents = read_bag(_synthetic(tmp_path))
    assert contents.topics == {"scan": "/scan", "imu": "/imu", "odom": "/odom", "ground_truth": "/ground_truth/pose"}
    kinds = {type(m) for m in contents.messages}
    assert kinds == {LaserScan, ImuSample, WheelOdometry}
    assert contents.ground_truth.shape == (20, 4)
    odom = [m for m in contents.messages if isinstance(m, WheelOdometry)]
    assert odom[3].pose.x == pytest.approx(1.15)


def test_two_laser_topics_must_be_named_and_a_wrong_name_lists_the_candidates(tmp_path: Path) -> None:
    bag = _synthetic(tmp_path, two_lasers=True)
    with pytest.raises(LogFormatError, match=r"2 scan topics, name one with --scan-topic: /scan, /scan_rear"):
        read_bag(bag)
    with pytest.raises(LogFormatError, match=r"scan topic '/front' is not in the bag; scan candidates: /scan, /scan_rear"):
        read_bag(bag, scan_topic="/front")
    with pytest.raises(LogFormatError, match="is a sensor_msgs/msg/Imu, not a scan type"):
        read_bag(bag, scan_topic="/imu")
    assert read_bag(bag, scan_topic="/scan_rear").topics["scan"] == "/scan_rear"


def test_empty_scans_nan_ranges_and_time_going_backwards_are_counted(tmp_path: Path) -> None:
    contents = read_bag(_synthetic(tmp_path, nan_scan=True, backwards=True))
    skipped = contents.stats.summary()["skipped"]
    assert skipped == {"empty scan": 1, "time backwards": 1}
    scans = [m for m in contents.messages if isinstance(m, LaserScan)]
    assert len(scans) == 18
    half_inf = [s for s in scans if np.isinf(s.ranges).any()]
    assert len(half_inf) == 1 and half_inf[0].valid_mask.sum() == half_inf[0].ranges.size // 2


def test_replay_bag_device_rebases_time_and_finishes(tmp_path: Path) -> None:
    dev = ReplayBag({"path": str(_synthetic(tmp_path))}, context=RuntimeContext())
    dev.setup()
    assert dev.time_offset == pytest.approx(1.0) and dev.ground_truth[0, 0] == pytest.approx(0.0)
    out = dev.read(0.05)
    assert all(m.header.stamp <= 0.05 + 1e-9 for m in out)
    dev.read(1e9)
    assert dev.finished() and math.isclose(dev.duration, 1.98, abs_tol=1e-6)
    dev.close()


def test_missing_and_garbage_bags_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no such bag"):
        read_bag(tmp_path / "nope.bag")
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all" * 10)
    with pytest.raises(LogFormatError, match="not a ROS 1 bag"):
        read_bag(junk)
