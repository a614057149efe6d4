"""ROS 1 / ROS 2 bags through ``rosbags``: topic discovery, message conversion, the ``replay-bag`` device.

Converted types: ``sensor_msgs/LaserScan`` and ``sensor_msgs/MultiEchoLaserScan`` (first echo) ->
:class:`LaserScan`; ``sensor_msgs/Imu`` -> :class:`ImuSample` (orientation kept when its covariance
does not say "unknown"); ``nav_msgs/Odometry`` -> :class:`WheelOdometry`. A ground-truth topic
(``/ground_truth/pose`` by default: ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry``) is kept
aside for scoring, never fed to SLAM.

Topics are found by themselves where a bag has one 2D laser topic and at most one IMU and one
odometry topic; otherwise they must be named, and the :class:`LogFormatError` lists the candidates.

A ROS 1 bag whose index is damaged (rosbags refuses it) is read again without the index by
:func:`scan_ros1_records`, which walks the records from the start and re-synchronises after a
corrupt stretch; what it skipped is reported.
"""

from __future__ import annotations

import bz2
import math
import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import (
    Attitude,
    Header,
    ImuSample,
    LaserScan,
    Message,
    Pose2D,
    WheelOdometry,
    stamp_of,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.replay.playback import Playback, shift_stamp

LASER_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/MultiEchoLaserScan")
IMU_TYPES = ("sensor_msgs/msg/Imu",)
ODOM_TYPES = ("nav_msgs/msg/Odometry",)
GROUND_TRUTH_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
DEFAULT_GROUND_TRUTH = "/ground_truth/pose"


def normalise_type(msgtype: str) -> str:
    """``sensor_msgs/LaserScan`` (ROS 1) -> ``sensor_msgs/msg/LaserScan`` (rosbags' names)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


@dataclass
class BagStats:
    messages: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)  # reason -> count
    first_problems: list[str] = field(default_factory=list)
    reader: str = "rosbags"
    recovered_bytes_skipped: int = 0

    def skip(self, reason: str, detail: str) -> None:
        self.skipped[reason] += 1
        if len(self.first_problems) < 5:
            self.first_problems.append(detail)

    def summary(self) -> dict[str, Any]:
        return {
            "reader": self.reader,
            "messages": dict(self.messages),
            "skipped": dict(self.skipped),
            "first_problems": list(self.first_problems),
            "bytes_skipped_without_index": self.recovered_bytes_skipped,
        }


@dataclass(slots=True)
class RawMessage:
    topic: str
    msgtype: str
    bag_time_ns: int
    raw: bytes
    ros1: bool


# --------------------------------------------------------------------------- ROS 1 without the index

_KNOWN_OPS = {0x02, 0x03, 0x04, 0x05, 0x06, 0x07}


def _parse_header(buf: bytes | memoryview, start: int, length: int) -> dict[str, bytes] | None:
    fields: dict[str, bytes] = {}
    i, end = start, start + length
    while i < end:
        if i + 4 > end:
            return None
        n = struct.unpack_from("<I", buf, i)[0]
        i += 4
        if n == 0 or i + n > end:
            return None
        kv = bytes(buf[i : i + n])
        i += n
        key, sep, value = kv.partition(b"=")
        if not sep:
            return None
        try:
            fields[key.decode("ascii")] = value
        except UnicodeDecodeError:
            return None
    return fields


def _record_at(buf: bytes | memoryview, pos: int) -> tuple[dict[str, bytes], int, int] | None:
    """(header fields, data start, data length) of a plausible record at ``pos``, else None."""
    if pos + 8 > len(buf):
        return None
    hl = struct.unpack_from("<I", buf, pos)[0]
    if hl < 6 or hl > 1 << 20 or pos + 4 + hl + 4 > len(buf):
        return None
    header = _parse_header(buf, pos + 4, hl)
    if header is None or len(header.get("op", b"")) != 1 or header["op"][0] not in _KNOWN_OPS:
        return None
    dl = struct.unpack_from("<I", buf, pos + 4 + hl)[0]
    data = pos + 8 + hl
    if data + dl > len(buf):
        return None
    return header, data, dl


def _resync(buf: bytes | memoryview, pos: int) -> int:
    """The next offset after ``pos`` where a plausible record starts, or len(buf)."""
    raw = bytes(buf) if isinstance(buf, memoryview) else buf
    search = pos + 1
    while True:
        hit = raw.find(b"op=", search)
        if hit < 0:
            return len(raw)
        for start in range(max(pos + 1, hit - 256), hit):
            if _record_at(raw, start) is not None:
                return start
        search = hit + 1


def scan_ros1_records(path: Path, stats: BagStats) -> Iterator[RawMessage]:
    """Every message of a ROS 1 bag, found by walking the records (no index needed)."""
    data = path.read_bytes()
    if not data.startswith(b"#ROSBAG V2.0\n"):
        raise LogFormatError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' magic)")
    connections: dict[int, tuple[str, str]] = {}
    pending: list[tuple[int, int, bytes]] = []  # messages seen before their connection record

    def walk(buf: bytes, start: int, where: str) -> Iterator[RawMessage]:
        pos = start
        while pos < len(buf):
            rec = _record_at(buf, pos)
            if rec is None:
                nxt = _resync(buf, pos)
                stats.recovered_bytes_skipped += nxt - pos
                stats.skip("corrupt bytes", f"{where}: unreadable record at byte {pos}, skipped {nxt - pos} bytes")
                pos = nxt
                continue
            header, dstart, dlen = rec
            op = header["op"][0]
            body = buf[dstart : dstart + dlen]
            if op == 0x05:  # chunk
                compression = header.get("compression", b"none").decode("ascii", "replace")
                try:
                    if compression == "none":
                        inner = body
                    elif compression == "bz2":
                        inner = bz2.decompress(body)
                    elif compression == "lz4":
                        import lz4.frame

                        inner = lz4.frame.decompress(body)
                    else:
                        raise LogFormatError(f"{path}: chunk at byte {pos}: unknown compression {compression!r}")
                except LogFormatError:
                    raise
                except Exception as exc:
                    stats.skip("bad chunk", f"{where}: chunk at byte {pos} does not decompress: {exc}")
                    inner = b""
                yield from walk(inner, 0, f"{where} chunk@{pos}")
            elif op == 0x07:  # connection
                conn = struct.unpack("<I", header["conn"])[0] if len(header.get("conn", b"")) == 4 else -1
                topic = header.get("topic", b"").decode("utf-8", "replace")
                fields = _parse_header(body, 0, len(body)) or {}
                msgtype = normalise_type(fields.get("type", b"").decode("utf-8", "replace"))
                connections[conn] = (topic, msgtype)
                for _, t, raw in [p for p in pending if p[0] == conn]:
                    yield RawMessage(topic, msgtype, t, raw, True)
                pending[:] = [p for p in pending if p[0] != conn]
            elif op == 0x02:  # message data
                if len(header.get("conn", b"")) != 4 or len(header.get("time", b"")) != 8:
                    stats.skip("bad message header", f"{where}: message at byte {pos} lacks conn/time")
                else:
                    conn = struct.unpack("<I", header["conn"])[0]
                    sec, nsec = struct.unpack("<II", header["time"])
                    t = sec * 1_000_000_000 + nsec
                    if conn in connections:
                        topic, msgtype = connections[conn]
                        yield RawMessage(topic, msgtype, t, bytes(body), True)
                    else:
                        pending.append((conn, t, bytes(body)))
            pos = dstart + dlen

    yield from walk(data, 13, str(path.name))
    if pending:
        stats.skip("no connection record", f"{len(pending)} messages whose connection record is missing")


# --------------------------------------------------------------------------- conversion


def _stamp(header: Any, bag_time_ns: int) -> float:
    s = header.stamp
    t = float(s.sec) + float(s.nanosec) * 1e-9
    return t if t > 0 else bag_time_ns * 1e-9


def _decode_multiecho_ros1(raw: bytes) -> tuple[float, str, np.ndarray, np.ndarray] | None:
    """Fast path for ROS 1 MultiEchoLaserScan: (stamp, frame, 7 floats, first-echo ranges), or None."""
    try:
        _seq, sec, nsec, flen = struct.unpack_from("<IIII", raw, 0)
        frame = raw[16 : 16 + flen].decode("utf-8", "replace")
        off = 16 + flen
        params = np.frombuffer(raw, dtype="<f4", count=7, offset=off).astype(np.float64)
        off += 28
        count = struct.unpack_from("<I", raw, off)[0]
        off += 4
        block = np.frombuffer(raw, dtype="<u4", count=2 * count, offset=off)
        if count and np.all(block[0::2] == 1):
            ranges = block[1::2].copy().view("<f4").astype(np.float32)
        else:
            ranges = np.full(count, np.nan, dtype=np.float32)
            for k in range(count):
                n = struct.unpack_from("<I", raw, off)[0]
                off += 4
                if n:
                    ranges[k] = struct.unpack_from("<f", raw, off)[0]
                off += 4 * n
        return sec + nsec * 1e-9, frame, params, ranges
    except (struct.error, ValueError):
        return None


def convert(msg: RawMessage, deserialize: Any) -> Message | None:
    """A trenchbot message from one raw bag message (None for types it does not convert)."""
    t = msg.msgtype
    if t == "sensor_msgs/msg/MultiEchoLaserScan" and msg.ros1:
        fast = _decode_multiecho_ros1(msg.raw)
        if fast is not None:
            stamp, frame, p, ranges = fast
            stamp = stamp if stamp > 0 else msg.bag_time_ns * 1e-9
            return LaserScan(Header(stamp, frame or "laser"), float(p[0]), float(p[1]), float(p[2]),
                             float(p[3]), float(p[4]), float(p[5]), float(p[6]), ranges)
    m = deserialize(msg)
    if t in LASER_TYPES:
        if t.endswith("MultiEchoLaserScan"):
            ranges = np.array([e.echoes[0] if len(e.echoes) else np.nan for e in m.ranges], dtype=np.float32)
        else:
            ranges = np.asarray(m.ranges, dtype=np.float32)
        intensities = np.zeros(0, dtype=np.float32)
        if not t.endswith("MultiEchoLaserScan") and len(m.intensities) == ranges.size:
            intensities = np.asarray(m.intensities, dtype=np.float32)
        return LaserScan(
            Header(_stamp(m.header, msg.bag_time_ns), m.header.frame_id or "laser"),
            float(m.angle_min), float(m.angle_max), float(m.angle_increment), float(m.time_increment),
            float(m.scan_time), float(m.range_min), float(m.range_max), ranges, intensities,
        )
    if t in IMU_TYPES:
        q = m.orientation
        orientation = None
        if float(m.orientation_covariance[0]) >= 0 and (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 0.0):
            orientation = Attitude.from_quaternion(q.x, q.y, q.z, q.w)
        w, a = m.angular_velocity, m.linear_acceleration
        return ImuSample(Header(_stamp(m.header, msg.bag_time_ns), m.header.frame_id or "imu"),
                         (float(w.x), float(w.y), float(w.z)), (float(a.x), float(a.y), float(a.z)), orientation)
    if t in ODOM_TYPES:
        p, q = m.pose.pose.position, m.pose.pose.orientation
        yaw = Attitude.from_quaternion(q.x, q.y, q.z, q.w).yaw
        return WheelOdometry(Header(_stamp(m.header, msg.bag_time_ns), m.header.frame_id or "odom"),
                             Pose2D(float(p.x), float(p.y), float(yaw)), float(m.twist.twist.linear.x),
                             float(m.twist.twist.angular.z))
    return None


def convert_ground_truth(msg: RawMessage, deserialize: Any) -> tuple[float, float, float, float] | None:
    m = deserialize(msg)
    pose = m.pose.pose if msg.msgtype == "nav_msgs/msg/Odometry" else m.pose
    q = pose.orientation
    yaw = Attitude.from_quaternion(q.x, q.y, q.z, q.w).yaw
    return _stamp(m.header, msg.bag_time_ns), float(pose.position.x), float(pose.position.y), float(yaw)


# --------------------------------------------------------------------------- reading a bag


@dataclass
class BagContents:
    messages: list[Message]
    ground_truth: np.ndarray  # (N, 4) stamp, x, y, yaw
    topics: dict[str, str]  # chosen role -> topic
    available: dict[str, str]  # topic -> type
    stats: BagStats


def _choose(role: str, wanted: str | None, types: Sequence[str], available: dict[str, str], path: Path,
            required: bool, exclude: Sequence[str] = ()) -> str | None:
    candidates = sorted(t for t, ty in available.items() if ty in types and t not in exclude)
    if wanted:
        if wanted not in available:
            raise LogFormatError(
                f"{path}: {role} topic {wanted!r} is not in the bag; {role} candidates: {', '.join(candidates) or 'none'}"
                f" (topics: {', '.join(f'{t} [{ty}]' for t, ty in sorted(available.items()))})"
            )
        if available[wanted] not in types:
            raise LogFormatError(f"{path}: topic {wanted!r} is a {available[wanted]}, not a {role} type "
                                 f"({', '.join(types)}); candidates: {', '.join(candidates) or 'none'}")
        return wanted
    if len(candidates) == 1:
        return candidates[0]
    if len(candidates) > 1:
        raise LogFormatError(f"{path}: {len(candidates)} {role} topics, name one with --{role}-topic: "
                             f"{', '.join(candidates)}")
    if required:
        raise LogFormatError(f"{path}: no {role} topic ({', '.join(types)}); topics in the bag: "
                             f"{', '.join(f'{t} [{ty}]' for t, ty in sorted(available.items())) or 'none'}")
    return None


def read_bag(
    path: str | Path,
    *,
    scan_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    ground_truth_topic: str | None = DEFAULT_GROUND_TRUTH,
    use_imu: bool = True,
    use_odometry: bool = True,
) -> BagContents:
    """Read and convert the chosen topics of a bag (ROS 1 file, or ROS 2 folder / .db3 / .mcap)."""
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: no such bag")
    stats = BagStats()
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    typestore2 = get_typestore(Stores.ROS2_JAZZY)
    raws: list[RawMessage] | None = None
    available: dict[str, str] = {}
    reader_error = ""
    try:
        from rosbags.highlevel import AnyReader

        with AnyReader([path]) as reader:
            for c in reader.connections:
                available[c.topic] = c.msgtype
            is_ros1 = reader.is2 is False if hasattr(reader, "is2") else path.is_file()
            raws = [RawMessage(c.topic, c.msgtype, ts, bytes(raw), bool(is_ros1)) for c, ts, raw in reader.messages()]
    except Exception as exc:  # rosbags raises assorted errors (AssertionError included) on a damaged index
        reader_error = f"{type(exc).__name__}: {exc}".strip(": ")
        raws = None
    if raws is None:
        if not path.is_file():
            raise LogFormatError(f"{path}: rosbags cannot read this bag ({reader_error})")
        stats.reader = f"record scan without the index (rosbags: {reader_error or 'refused the index'})"
        raws = list(scan_ros1_records(path, stats))
        available = {}
        for r in raws:
            available.setdefault(r.topic, r.msgtype)
        if not raws:
            raise LogFormatError(f"{path}: damaged bag and no message could be recovered ({reader_error})")

    def deserialize(msg: RawMessage) -> Any:
        if msg.ros1:
            return typestore.deserialize_ros1(msg.raw, msg.msgtype)
        return typestore2.deserialize_cdr(msg.raw, msg.msgtype)

    gt_topic = ground_truth_topic if ground_truth_topic in available else None
    exclude = [gt_topic] if gt_topic else []
    topics: dict[str, str] = {}
    scan = _choose("scan", scan_topic, LASER_TYPES, available, path, True)
    assert scan is not None
    topics["scan"] = scan
    if use_imu:
        imu = _choose("imu", imu_topic, IMU_TYPES, available, path, bool(imu_topic))
        if imu:
            topics["imu"] = imu
    if use_odometry:
        odom = _choose("odom", odom_topic, ODOM_TYPES, available, path, bool(odom_topic), exclude)
        if odom:
            topics["odom"] = odom
    if gt_topic:
        topics["ground_truth"] = gt_topic
    wanted = {v: k for k, v in topics.items()}
    out: list[Message] = []
    truth: list[tuple[float, float, float, float]] = []
    last: dict[str, float] = {}
    for raw in raws:
        role = wanted.get(raw.topic)
        if role is None:
            continue
        try:
            if role == "ground_truth":
                gt = convert_ground_truth(raw, deserialize)
                if gt is not None and all(math.isfinite(v) for v in gt):
                    truth.append(gt)
                continue
            message = convert(raw, deserialize)
        except Exception as exc:
            stats.skip("undecodable", f"{raw.topic}: message at bag time {raw.bag_time_ns * 1e-9:.6f} does not "
                                      f"decode as {raw.msgtype}: {type(exc).__name__}: {exc}")
            continue
        if message is None:
            continue
        stamp = stamp_of(message)
        if not math.isfinite(stamp):
            stats.skip("bad stamp", f"{raw.topic}: non-finite stamp")
            continue
        if stamp < last.get(raw.topic, -math.inf):
            stats.skip("time backwards", f"{raw.topic}: stamp {stamp:.6f} before {last[raw.topic]:.6f}")
            continue
        if isinstance(message, LaserScan) and not np.any(message.valid_mask):
            stats.skip("empty scan", f"{raw.topic}: scan at {stamp:.6f} has no valid range")
            last[raw.topic] = stamp
            continue
        last[raw.topic] = stamp
        stats.messages[raw.topic] += 1
        out.append(message)
    if not any(isinstance(m, LaserScan) for m in out):
        raise LogFormatError(f"{path}: topic {scan!r} gave no usable scan ({dict(stats.skipped)})")
    out.sort(key=stamp_of)
    gt_arr = np.array(sorted(truth), dtype=np.float64).reshape(-1, 4)
    return BagContents(out, gt_arr, topics, available, stats)


class ReplayBag(Playback):
    """Replays a ROS 1 / ROS 2 bag: laser (LaserScan / MultiEchoLaserScan), IMU and odometry topics."""

    name: ClassVar[str] = "replay-bag"

    class Config(PluginConfig):
        path: str = Field("", description="bag file (ROS 1) or folder (ROS 2); empty = nothing to replay")
        scan_topic: str | None = Field(None, description="laser topic; found by itself when there is one")
        imu_topic: str | None = None
        odom_topic: str | None = None
        ground_truth_topic: str | None = Field(DEFAULT_GROUND_TRUTH, description="kept for scoring only")
        use_imu: bool = True
        use_odometry: bool = True
        rebase_time: bool = Field(True, description="shift stamps so the bag starts at t = 0 s")

    config: Config

    def on_configure(self) -> None:
        self.messages: list[Message] = []
        self.ground_truth = np.zeros((0, 4))
        self.topics: dict[str, str] = {}
        self.stats = BagStats()
        self.time_offset = 0.0
        self._next = 0
        c = self.config
        if not c.path:
            return
        contents = read_bag(c.path, scan_topic=c.scan_topic, imu_topic=c.imu_topic, odom_topic=c.odom_topic,
                            ground_truth_topic=c.ground_truth_topic, use_imu=c.use_imu, use_odometry=c.use_odometry)
        self.stats = contents.stats
        self.topics = contents.topics
        self.time_offset = stamp_of(contents.messages[0]) if c.rebase_time else 0.0
        self.messages = [shift_stamp(m, self.time_offset) for m in contents.messages]
        gt = contents.ground_truth.copy()
        if gt.size:
            gt[:, 0] -= self.time_offset
        self.ground_truth = gt


PLUGINS = [ReplayBag]
