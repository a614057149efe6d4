"""The hand-written CDR fast paths are byte-identical to rosbags' serializer."""

from __future__ import annotations

import numpy as np
import pytest
from trenchbot.core.messages import Attitude, Header, ImuSample, Pose2D, PoseStamped, WheelOdometry
from trenchbot.sim.rosbag import (
    TYPESTORE,
    T,
    _quaternion,
    _vec3,
    header,
    imu_cdr,
    odometry_cdr,
    pose_stamped_cdr,
)


@pytest.mark.parametrize("frame", ["imu", "i", "imu_link", "a_longer_frame_name"])
def test_imu_cdr_matches_rosbags(frame):
    m = ImuSample(Header(12.345678901, frame), (0.1, -0.2, 0.3), (1.0, 2.0, 9.81))
    cov = np.zeros(9)
    cov[0] = -1
    ref = TYPESTORE.serialize_cdr(T["sensor_msgs/msg/Imu"](
        header=header(m.header.stamp, frame), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=cov, angular_velocity=_vec3(m.angular_velocity), angular_velocity_covariance=np.zeros(9),
        linear_acceleration=_vec3(m.linear_acceleration), linear_acceleration_covariance=np.zeros(9),
    ), "sensor_msgs/msg/Imu")
    assert bytes(ref) == imu_cdr(m)


@pytest.mark.parametrize(("frame", "child"), [("odom", "base_link"), ("o", "b"), ("odometry", "base_footprint_x")])
def test_odometry_cdr_matches_rosbags(frame, child):
    m = WheelOdometry(Header(3.25, frame), Pose2D(1.5, -0.25, 0.7), 0.19, -0.02)
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=1.5, y=-0.25, z=0.0),
                                         orientation=_quaternion(0.0, 0.0, 0.7)), covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=_vec3((0.19, 0.0, 0.0)), angular=_vec3((0.0, 0.0, -0.02))),
        covariance=np.zeros(36))
    ref = TYPESTORE.serialize_cdr(T["nav_msgs/msg/Odometry"](header=header(3.25, frame), child_frame_id=child, pose=pose,
                                                             twist=twist), "nav_msgs/msg/Odometry")
    assert bytes(ref) == odometry_cdr(m, child)


def test_pose_stamped_cdr_matches_rosbags():
    m = PoseStamped(Header(7.5, "ground_truth"), Pose2D(3.0, 1.0, 0.4), Attitude(0.01, -0.02, 0.4), 0.05)
    q = _quaternion(0.01, -0.02, 0.4)
    ref = TYPESTORE.serialize_cdr(T["geometry_msgs/msg/PoseStamped"](
        header=header(7.5, "world"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=3.0, y=1.0, z=0.05), orientation=q),
    ), "geometry_msgs/msg/PoseStamped")
    assert bytes(ref) == pose_stamped_cdr(7.5, "world", 3.0, 1.0, 0.05, (q.x, q.y, q.z, q.w))
    assert m.header.frame_id == "ground_truth"
