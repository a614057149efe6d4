"""Write core messages to a ROS 2 bag with ``rosbags`` (no ROS install), standard message types.

Topics (MCAP storage by default, as ../shared/docs/reference/ros2-interop.md recommends):

==========================  ================================  ========================================
topic                       type                              from
==========================  ================================  ========================================
/scan                       sensor_msgs/msg/LaserScan         LaserScan (frame ``laser``)
/depth/image_raw            sensor_msgs/msg/Image (16UC1 mm)  DepthImage (0 = no return, like the Astra)
/depth/camera_info          sensor_msgs/msg/CameraInfo        the DepthImage's intrinsics
/imu                        sensor_msgs/msg/Imu               ImuSample (orientation covariance -1)
/odom                       nav_msgs/msg/Odometry             WheelOdometry (odom -> base_link)
/ground_truth/pose          geometry_msgs/msg/PoseStamped     PoseStamped from ``trench-sim`` (world)
/ir/image_raw               sensor_msgs/msg/Image (32FC1 C)   thermal Image
/env/temperature            sensor_msgs/msg/Temperature       TemperatureReading
/env/humidity               sensor_msgs/msg/RelativeHumidity  HumidityReading (fraction 0..1)
/env/gas/<species>          std_msgs/msg/Float32              GasReading (ch4 %LEL, co/h2s ppm, o2 %vol)
/env/water_depth            std_msgs/msg/Float32              WaterLevelReading (m)
==========================  ================================  ========================================

ROS has no standard gas message, so the gas readings and the water depth go out as plain
``std_msgs/Float32`` (unit in the topic name); the bag time of each is the reading's stamp.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import (
    DepthImage,
    GasReading,
    HumidityReading,
    Image,
    ImuSample,
    LaserScan,
    Message,
    PoseStamped,
    TemperatureReading,
    WaterLevelReading,
    WheelOdometry,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types


def _qos(reliable: bool = True) -> Qos:
    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.VOLATILE, zero, zero, QosLiveliness.AUTOMATIC, zero, False,
    )


def ros_time(stamp: float) -> Any:
    ns = round(stamp * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(stamp: float, frame_id: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=ros_time(stamp), frame_id=frame_id)


def _quaternion(roll: float, pitch: float, yaw: float) -> Any:
    x, y, z, w = _quat_tuple(roll, pitch, yaw)
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _vec3(v: tuple[float, float, float]) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _image(stamp: float, frame_id: str, data: np.ndarray, encoding: str) -> Any:
    data = np.ascontiguousarray(data)
    h, w = data.shape[:2]
    raw = data.view(np.uint8).reshape(-1)
    return T["sensor_msgs/msg/Image"](
        header=header(stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=int(raw.size // h), data=raw,
    )


def _cdr_header(stamp: float, frame_id: str) -> bytes:
    """CDR (little endian) payload of a std_msgs/Header, unpadded (starts at payload offset 0)."""
    ns = round(stamp * 1e9)
    name = frame_id.encode() + b"\x00"
    return struct.pack("<iII", ns // 1_000_000_000, ns % 1_000_000_000, len(name)) + name


def _cdr_prefix(stamp: float, frame_id: str) -> bytes:
    """Encapsulation header + std_msgs/Header, padded so that a float64 can follow."""
    body = _cdr_header(stamp, frame_id)
    return b"\x00\x01\x00\x00" + body + b"\x00" * (-len(body) % 8)


_IMU_TAIL = struct.Struct("<37d")
_UNKNOWN_ORIENTATION = (0.0, 0.0, 0.0, 1.0, -1.0) + (0.0,) * 8
_ZERO9 = (0.0,) * 9


def imu_cdr(sample: ImuSample) -> bytes:
    """sensor_msgs/msg/Imu in CDR without building a rosbags message (12,000 per minute at 200 Hz).

    Byte-identical to ``TYPESTORE.serialize_cdr`` (tested); only for samples without orientation.
    """
    return _cdr_prefix(sample.header.stamp, sample.header.frame_id) + _IMU_TAIL.pack(
        *_UNKNOWN_ORIENTATION, *sample.angular_velocity, *_ZERO9, *sample.linear_acceleration, *_ZERO9
    )


_POSE = struct.Struct("<7d")
_ODOM_TAIL = struct.Struct("<85d")
_ZERO36 = (0.0,) * 36


def _cdr_string(text: str, offset: int) -> bytes:
    """A CDR string at payload offset ``offset`` (4-aligned), padded so the next double is 8-aligned."""
    name = text.encode() + b"\x00"
    body = struct.pack("<I", len(name)) + name
    return body + b"\x00" * (-(offset + len(body)) % 8)


def pose_stamped_cdr(stamp: float, frame_id: str, x: float, y: float, z: float, q: tuple[float, float, float, float]) -> bytes:
    """geometry_msgs/msg/PoseStamped in CDR, byte-identical to ``TYPESTORE.serialize_cdr`` (tested)."""
    return _cdr_prefix(stamp, frame_id) + _POSE.pack(x, y, z, *q)


def odometry_cdr(m: WheelOdometry, child_frame_id: str = "base_link") -> bytes:
    """nav_msgs/msg/Odometry in CDR (zero covariances), byte-identical to ``TYPESTORE.serialize_cdr``."""
    head = _cdr_header(m.header.stamp, m.header.frame_id)
    head += b"\x00" * (-len(head) % 4)
    prefix = b"\x00\x01\x00\x00" + head
    child = _cdr_string(child_frame_id, len(head))
    q = _quat_tuple(0.0, 0.0, m.pose.yaw)
    return prefix + child + _ODOM_TAIL.pack(m.pose.x, m.pose.y, 0.0, *q, *_ZERO36, m.linear, 0.0, 0.0, 0.0, 0.0,
                                             m.angular, *_ZERO36)


def _quat_tuple(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


class BagRecorder:
    """Collects core messages and writes them to a ROS 2 bag folder (``Writer`` semantics: the
    folder must not exist). Use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path, *, storage: str = "mcap") -> None:
        self.path = Path(path)
        if self.path.exists():
            raise ConfigError("the bag folder already exists (rosbags will not overwrite it)", source=str(self.path))
        plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise ConfigError(f"unknown bag storage {storage!r} (use mcap or sqlite3)", key_path="storage")
        self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def _write(self, topic: str, msgtype: str, stamp: float, msg: Any) -> None:
        self._write_raw(topic, msgtype, stamp, TYPESTORE.serialize_cdr(msg, msgtype))

    def _write_raw(self, topic: str, msgtype: str, stamp: float, cdr: bytes | memoryview) -> None:
        conn = self.connections.get(topic)
        if conn is None:
            conn = self.writer.add_connection(topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[_qos()])
            self.connections[topic] = conn
        self.writer.write(conn, round(stamp * 1e9), cdr)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def write(self, message: Message, source: str = "") -> None:
        """Convert one core message and write it to its topic; other message types are skipped."""
        if isinstance(message, LaserScan):
            m = message
            msg = T["sensor_msgs/msg/LaserScan"](
                header=header(m.header.stamp, m.header.frame_id), angle_min=m.angle_min, angle_max=m.angle_max,
                angle_increment=m.angle_increment, time_increment=m.time_increment, scan_time=m.scan_time,
                range_min=m.range_min, range_max=m.range_max, ranges=np.asarray(m.ranges, dtype=np.float32),
                intensities=np.asarray(m.intensities, dtype=np.float32),
            )
            self._write("/scan", "sensor_msgs/msg/LaserScan", m.header.stamp, msg)
        elif isinstance(message, DepthImage):
            m = message
            d = m.depth
            ok = np.isfinite(d)
            mm = np.zeros(d.shape, dtype="<u2")
            mm[ok] = np.clip(np.rint(d[ok] * 1000.0), 0, 65535).astype("<u2")
            stamp = m.header.stamp
            self._write("/depth/image_raw", "sensor_msgs/msg/Image", stamp, _image(stamp, m.header.frame_id, mm, "16UC1"))
            k = m.intrinsics
            info = T["sensor_msgs/msg/CameraInfo"](
                header=header(stamp, m.header.frame_id), height=k.height, width=k.width, distortion_model="plumb_bob",
                d=np.zeros(5), k=np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], dtype=np.float64),
                r=np.eye(3).reshape(-1), p=np.array([k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], dtype=np.float64),
                binning_x=0, binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            )
            self._write("/depth/camera_info", "sensor_msgs/msg/CameraInfo", stamp, info)
        elif isinstance(message, ImuSample) and message.orientation is None:
            self._write_raw("/imu", "sensor_msgs/msg/Imu", message.header.stamp, imu_cdr(message))
        elif isinstance(message, ImuSample):
            m = message
            cov_unknown = np.zeros(9)
            cov_unknown[0] = -1.0
            orientation = (_quaternion(m.orientation.roll, m.orientation.pitch, m.orientation.yaw)
                           if m.orientation is not None else T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            msg = T["sensor_msgs/msg/Imu"](
                header=header(m.header.stamp, m.header.frame_id), orientation=orientation,
                orientation_covariance=np.zeros(9) if m.orientation is not None else cov_unknown,
                angular_velocity=_vec3(m.angular_velocity), angular_velocity_covariance=np.zeros(9),
                linear_acceleration=_vec3(m.linear_acceleration), linear_acceleration_covariance=np.zeros(9),
            )
            self._write("/imu", "sensor_msgs/msg/Imu", m.header.stamp, msg)
        elif isinstance(message, WheelOdometry):
            self._write_raw("/odom", "nav_msgs/msg/Odometry", message.header.stamp, odometry_cdr(message))
        elif isinstance(message, PoseStamped) and message.header.frame_id == "ground_truth":
            m = message
            att = m.attitude
            q = _quat_tuple(att.roll, att.pitch, att.yaw) if att is not None else _quat_tuple(0.0, 0.0, m.pose.yaw)
            cdr = pose_stamped_cdr(m.header.stamp, "world", m.pose.x, m.pose.y, m.z, q)
            self._write_raw("/ground_truth/pose", "geometry_msgs/msg/PoseStamped", m.header.stamp, cdr)
        elif isinstance(message, WheelOdometry):  # pragma: no cover - the generic path, kept as the reference
            m = message
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=m.pose.x, y=m.pose.y, z=0.0),
                    orientation=_quaternion(0.0, 0.0, m.pose.yaw),
                ),
                covariance=np.zeros(36),
            )
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=_vec3((m.linear, 0.0, 0.0)), angular=_vec3((0.0, 0.0, m.angular))),
                covariance=np.zeros(36),
            )
            msg = T["nav_msgs/msg/Odometry"](
                header=header(m.header.stamp, m.header.frame_id), child_frame_id="base_link", pose=pose, twist=twist
            )
            self._write("/odom", "nav_msgs/msg/Odometry", m.header.stamp, msg)
        elif isinstance(message, PoseStamped):
            m = message
            att = m.attitude
            q = _quaternion(att.roll, att.pitch, att.yaw) if att is not None else _quaternion(0.0, 0.0, m.pose.yaw)
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=header(m.header.stamp, "world" if m.header.frame_id == "ground_truth" else m.header.frame_id),
                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=m.pose.x, y=m.pose.y, z=m.z),
                                                 orientation=q),
            )
            topic = "/ground_truth/pose" if m.header.frame_id == "ground_truth" else f"/{source or 'pose'}/pose"
            self._write(topic, "geometry_msgs/msg/PoseStamped", m.header.stamp, msg)
        elif isinstance(message, Image):
            m = message
            data = np.asarray(m.data)
            if m.encoding == "32FC1":
                data = data.astype("<f4")
            topic = f"/{source or 'camera'}/image_raw"
            self._write(topic, "sensor_msgs/msg/Image", m.header.stamp, _image(m.header.stamp, m.header.frame_id, data, m.encoding))
        elif isinstance(message, TemperatureReading):
            msg = T["sensor_msgs/msg/Temperature"](header=header(message.header.stamp, message.header.frame_id),
                                                   temperature=float(message.celsius), variance=0.0)
            self._write("/env/temperature", "sensor_msgs/msg/Temperature", message.header.stamp, msg)
        elif isinstance(message, HumidityReading):
            msg = T["sensor_msgs/msg/RelativeHumidity"](header=header(message.header.stamp, message.header.frame_id),
                                                        relative_humidity=float(message.relative_percent) / 100.0, variance=0.0)
            self._write("/env/humidity", "sensor_msgs/msg/RelativeHumidity", message.header.stamp, msg)
        elif isinstance(message, GasReading):
            msg = T["std_msgs/msg/Float32"](data=float(message.value))
            self._write(f"/env/gas/{message.species.value.lower()}", "std_msgs/msg/Float32", message.header.stamp, msg)
        elif isinstance(message, WaterLevelReading):
            msg = T["std_msgs/msg/Float32"](data=float(message.depth_m))
            self._write("/env/water_depth", "std_msgs/msg/Float32", message.header.stamp, msg)

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
