"""Small ROS 2 bags written with rosbags, for the replay tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def _time(stamp: float):
    ns = round(stamp * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(stamp: float, frame: str):
    return T["std_msgs/msg/Header"](stamp=_time(stamp), frame_id=frame)


def _quat(yaw: float):
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def laser(stamp: float, ranges: np.ndarray):
    n = ranges.size
    return T["sensor_msgs/msg/LaserScan"](
        header=_header(stamp, "laser"), angle_min=-math.pi, angle_max=math.pi - 2 * math.pi / n,
        angle_increment=2 * math.pi / n, time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=12.0,
        ranges=ranges.astype(np.float32), intensities=np.zeros(0, dtype=np.float32))


def imu(stamp: float, wz: float = 0.0):
    v = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=_header(stamp, "imu"), orientation=_quat(0.0), orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=v(x=0.0, y=0.0, z=wz), angular_velocity_covariance=np.zeros(9),
        linear_acceleration=v(x=0.0, y=0.0, z=9.81), linear_acceleration_covariance=np.zeros(9))


def odometry(stamp: float, x: float, y: float, yaw: float):
    g = T
    pose = g["geometry_msgs/msg/PoseWithCovariance"](
        pose=g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(yaw)),
        covariance=np.zeros(36))
    twist = g["geometry_msgs/msg/TwistWithCovariance"](
        twist=g["geometry_msgs/msg/Twist"](linear=g["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.0),
                                          angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
        covariance=np.zeros(36))
    return g["nav_msgs/msg/Odometry"](header=_header(stamp, "odom"), child_frame_id="base_link", pose=pose, twist=twist)


def pose_stamped(stamp: float, x: float, y: float, yaw: float):
    g = T
    return g["geometry_msgs/msg/PoseStamped"](header=_header(stamp, "world"), pose=g["geometry_msgs/msg/Pose"](
        position=g["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(yaw)))


def write_bag(path: Path, messages: list[tuple[str, str, float, object]]) -> Path:
    """``messages``: (topic, msgtype, bag time, message) in any order."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for topic, msgtype, stamp, msg in sorted(messages, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=TS)
            writer.write(conns[topic], round(stamp * 1e9), TS.serialize_cdr(msg, msgtype))
    return path
