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
corrupt stretch; an MCAP file without its summary or footer (a recording that was killed, a
truncated copy) is read the same way by :func:`scan_mcap_records`, and a ROS 2 folder whose
``metadata.yaml`` is damaged by reading its storage file directly (:func:`read_sqlite3_messages`
for ``.db3``). What was skipped is counted by reason and the first problems are named (file, byte
offset or row, topic): :class:`BagStats`.

Before rosbags opens a file, :func:`check_layout` walks its top-level records and checks every
length field against the file's size: rosbags reads a length and allocates it before it finds the
file too short, so a damaged length would allocate gigabytes. A file that fails the check goes to
the record scan instead. Every size the scans allocate (headers, chunks, decompressed chunks,
``metadata.yaml``) is bounded the same way. Everything rosbags, sqlite3, yaml or struct raise on a
damaged bag comes out as one :class:`LogFormatError` line naming the bag.
"""

from __future__ import annotations

import bz2
import math
import sqlite3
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


# --------------------------------------------------------------------------- layout checks and limits

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: a ROS 1 record header longer than this is damage (real ones are under a kilobyte)
MAX_RECORD_HEADER = 1 << 20
#: a chunk that says it decompresses to more than this is skipped, not decompressed
MAX_CHUNK_BYTES = 256 << 20
#: a metadata.yaml larger than this is not parsed
MAX_METADATA_BYTES = 1 << 20


def one_line(text: str, limit: int = 400) -> str:
    """``text`` on one line (whitespace runs collapsed), at most ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def _problem(exc: BaseException) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text at byte {exc.start}"
    return one_line(f"{type(exc).__name__}: {exc}".strip(": "))


def check_ros1_layout(path: Path) -> str | None:
    """The first top-level record of a ROS 1 bag whose lengths run past the end of the file, or None."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        if fh.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            return "no '#ROSBAG V2.0' magic"
        pos = len(ROS1_MAGIC)
        while pos < size:
            fh.seek(pos)
            head = fh.read(4)
            if len(head) < 4:
                return f"record at byte {pos}: cut short ({size - pos} bytes left)"
            hl = struct.unpack("<I", head)[0]
            if hl > MAX_RECORD_HEADER or pos + 8 + hl > size:
                return f"record at byte {pos}: header length {hl} runs past the end of the file ({size} bytes)"
            fh.seek(pos + 4 + hl)
            dl = struct.unpack("<I", fh.read(4))[0]
            if pos + 8 + hl + dl > size:
                return f"record at byte {pos}: data length {dl} runs past the end of the file ({size} bytes)"
            pos += 8 + hl + dl
    return None


def check_mcap_layout(path: Path) -> str | None:
    """The first top-level MCAP record whose length runs past the end of the file (or a missing footer),
    or None."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return "no MCAP magic at the start"
        pos = len(MCAP_MAGIC)
        while True:
            fh.seek(pos)
            head = fh.read(9)
            if len(head) < 9:
                return f"cut short at byte {pos}: no footer record"
            op, length = struct.unpack("<BQ", head)
            if pos + 9 + length > size:
                return f"record 0x{op:02x} at byte {pos}: length {length} runs past the end of the file ({size} bytes)"
            pos += 9 + length
            if op == 0x02:  # footer
                fh.seek(pos)
                if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    return f"no MCAP magic after the footer at byte {pos}"
                return None


def check_metadata(folder: Path) -> str | None:
    """What is wrong with a ROS 2 folder's metadata.yaml (not UTF-8, not YAML, no bag information, no
    topics), with the line where yaml says so; None when it looks usable."""
    import yaml

    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return "metadata.yaml: missing"
    raw = meta.read_bytes()
    if len(raw) > MAX_METADATA_BYTES:
        return f"metadata.yaml: {len(raw)} bytes, over {MAX_METADATA_BYTES}"
    try:
        doc = yaml.safe_load(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return f"metadata.yaml: not UTF-8 text at byte {exc.start}"
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        return one_line(f"metadata.yaml{where}: not YAML ({getattr(exc, 'problem', None) or exc})")
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return "metadata.yaml: no 'rosbag2_bagfile_information' mapping"
    topics = info.get("topics_with_message_count")
    if not isinstance(topics, list) or not all(
            isinstance(t, dict) and isinstance(t.get("topic_metadata"), dict) for t in topics):
        return "metadata.yaml: 'topics_with_message_count' is not a list of topics"
    return None


def storage_files(path: Path) -> list[Path]:
    """The files rosbags would open for ``path``: the file itself, or a ROS 2 folder's storage files."""
    if path.is_file():
        return [path]
    return sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def check_layout(path: Path) -> str | None:
    """The first length field of a bag (ROS 1 file, MCAP file, ROS 2 folder) that is past the end of its
    file, or an over-large metadata.yaml, named with the file and byte; None when rosbags may read it."""
    try:
        if path.is_dir():
            problem = check_metadata(path)
            if problem:
                return problem
        for f in storage_files(path):
            problem = None
            if f.suffix == ".mcap":
                problem = check_mcap_layout(f)
            elif f.suffix != ".db3" and path.is_file():
                problem = check_ros1_layout(f)
            if problem:
                return f"{f.name}: {problem}"
    except OSError as exc:
        return f"{path}: {exc.strerror or exc}"
    return None


def _decompress(compression: str, body: bytes, size: int) -> bytes:
    """A chunk's records, decompressed to at most ``size`` bytes (the size its header declares)."""
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"declares {size} bytes decompressed, over {MAX_CHUNK_BYTES}")
    if compression in ("", "none"):
        return body
    if compression == "bz2":
        out = bz2.BZ2Decompressor().decompress(body, max_length=size + 1)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(body, max_length=size + 1)
    elif compression == "zstd":
        try:
            import zstandard  # type: ignore[import-not-found]
        except ImportError:
            raise ValueError("zstd chunk and the zstandard package is not installed") from None
        out = zstandard.ZstdDecompressor().decompress(body, max_output_size=size + 1)
    else:
        raise ValueError(f"unknown compression {compression!r}")
    if len(out) > size:
        raise ValueError(f"decompresses to more than the {size} bytes it declares")
    return out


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
    if hl < 6 or hl > MAX_RECORD_HEADER or pos + 4 + hl + 4 > len(buf):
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
    if not data.startswith(ROS1_MAGIC):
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
                raw_size = header.get("size", b"")
                size = struct.unpack("<I", raw_size)[0] if len(raw_size) == 4 else len(body)
                if compression not in ("none", "bz2", "lz4"):
                    raise LogFormatError(f"{path}: chunk at byte {pos}: unknown compression {compression!r}")
                try:
                    inner = _decompress(compression, bytes(body), size)
                except Exception as exc:  # bz2 / lz4 raise OSError, ValueError, RuntimeError on damage
                    stats.skip("bad chunk", f"{where}: chunk at byte {pos} does not decompress: {_problem(exc)}")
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


# --------------------------------------------------------------------------- MCAP without the summary


def _mcap_str(buf: bytes, off: int, end: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", buf, off)[0]
    if off + 4 + n > end:
        raise ValueError(f"string of {n} bytes runs past its record")
    return buf[off + 4 : off + 4 + n].decode("utf-8"), off + 4 + n


def _mcap_resync(buf: bytes, start: int, end: int) -> int:
    """The first offset in ``(start, end)`` where a chain of two plausible MCAP records begins (a known
    opcode whose length fits, followed by the end or by another such record), or ``end``."""
    if end - start < 10:
        return end
    arr = np.frombuffer(buf, dtype=np.uint8, count=end, offset=0)
    cand = np.flatnonzero((arr[start + 1 : end - 8] >= 0x01) & (arr[start + 1 : end - 8] <= 0x0F)) + start + 1
    if cand.size == 0:
        return end
    lengths = np.zeros(cand.size, dtype=np.uint64)
    for k in range(8):
        lengths |= arr[cand + 1 + k].astype(np.uint64) << np.uint64(8 * k)
    room = (end - cand - 9).astype(np.uint64)
    fits = lengths <= room
    cand, lengths = cand[fits], lengths[fits].astype(np.int64)
    nxt = cand + 9 + lengths
    ok = nxt == end
    inside = np.flatnonzero(nxt + 9 <= end)
    for i in inside:  # the second record of the chain
        q = int(nxt[i])
        op2, len2 = struct.unpack_from("<BQ", buf, q)
        if 0x01 <= op2 <= 0x0F and q + 9 + len2 <= end:
            ok[i] = True
            break
    hits = np.flatnonzero(ok)
    return int(cand[hits[0]]) if hits.size else end


def scan_mcap_records(path: Path, stats: BagStats) -> Iterator[RawMessage]:
    """Every message of an MCAP file found by walking its records from the start (no summary, index or
    footer needed): a truncated or partly damaged file gives what lies before the damage."""
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise LogFormatError(f"{path}: not an MCAP file (no MCAP magic)")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}  # id -> (topic, schema id)
    pending: list[tuple[int, int, bytes]] = []

    def channel_type(cid: int) -> tuple[str, str] | None:
        if cid not in channels or channels[cid][1] not in schemas:
            return None  # kept until the channel (and its schema) is known: the summary repeats them
        topic, sid = channels[cid]
        return topic, normalise_type(schemas[sid])

    def walk(buf: bytes, start: int, end: int, where: str) -> Iterator[RawMessage]:
        pos = start
        while pos < end:
            if pos + 9 > end:
                stats.recovered_bytes_skipped += end - pos
                stats.skip("cut short", f"{where}: record at byte {pos} is cut short ({end - pos} bytes left)")
                return
            op, length = struct.unpack_from("<BQ", buf, pos)
            body, body_end = pos + 9, pos + 9 + length
            if body_end > end or not 0x01 <= op <= 0x0F:
                nxt = _mcap_resync(buf, pos, end)
                stats.recovered_bytes_skipped += nxt - pos
                what = f"claims {length} bytes, {end - body} left" if body_end > end else "has an unknown opcode"
                stats.skip("corrupt bytes", f"{where}: record 0x{op:02x} at byte {pos} {what}: skipped "
                                            f"{nxt - pos} bytes")
                pos = nxt
                continue
            try:
                if op == 0x03:  # schema
                    sid = struct.unpack_from("<H", buf, body)[0]
                    name, _ = _mcap_str(buf, body + 2, body_end)
                    schemas[sid] = name
                elif op == 0x04:  # channel
                    cid, sid = struct.unpack_from("<HH", buf, body)
                    topic, _ = _mcap_str(buf, body + 4, body_end)
                    channels[cid] = (topic, sid)
                    for c, t, raw in [p for p in pending if p[0] == cid]:
                        known = channel_type(c)
                        if known:
                            yield RawMessage(known[0], known[1], t, raw, False)
                    pending[:] = [p for p in pending if p[0] != cid]
                elif op == 0x05:  # message
                    cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", buf, body)
                    raw = bytes(buf[body + 22 : body_end])
                    known = channel_type(cid)
                    if known:
                        yield RawMessage(known[0], known[1], log_time, raw, False)
                    else:
                        pending.append((cid, log_time, raw))
                elif op == 0x06:  # chunk
                    _t0, _t1, usize, _crc = struct.unpack_from("<QQQI", buf, body)
                    compression, off = _mcap_str(buf, body + 28, body_end)
                    rlen = struct.unpack_from("<Q", buf, off)[0]
                    if off + 8 + rlen > body_end:
                        raise ValueError(f"records of {rlen} bytes run past the chunk")
                    inner = _decompress(compression, bytes(buf[off + 8 : off + 8 + rlen]), usize)
                    yield from walk(inner, 0, len(inner), f"{where} chunk@{pos}")
            except LogFormatError:
                raise
            except (struct.error, ValueError, OSError, RuntimeError) as exc:
                stats.skip("bad record", f"{where}: record 0x{op:02x} at byte {pos}: {_problem(exc)}")
            if op == 0x02:  # footer: the end
                return
            pos = body_end

    yield from walk(data, len(MCAP_MAGIC), len(data), path.name)
    if pending:
        stats.skip("no channel record", f"{len(pending)} messages whose channel record is missing")


def read_sqlite3_messages(path: Path, stats: BagStats) -> Iterator[RawMessage]:
    """The messages of a ROS 2 ``.db3`` file read with sqlite3 alone (no metadata.yaml), row by row;
    the rows after a damaged page are counted as skipped."""
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise LogFormatError(f"{path}: sqlite3 cannot open it ({_problem(exc)})") from None
    db.text_factory = lambda b: b.decode("utf-8", "replace")  # a damaged topic name is not an error here
    try:
        try:
            topics = {int(i): (str(n), normalise_type(str(t)))
                      for i, n, t in db.execute("SELECT id, name, type FROM topics")}
            rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")
        except (sqlite3.Error, ValueError) as exc:
            raise LogFormatError(f"{path}: sqlite3 cannot read its topics and messages ({_problem(exc)})") from None
        read = 0
        while True:
            try:
                row = rows.fetchone()
            except (sqlite3.Error, ValueError) as exc:
                stats.skip("damaged database", f"{path.name}: rows after row {read} unreadable: {_problem(exc)}")
                return
            if row is None:
                return
            read += 1
            tid, stamp, blob = row
            if tid not in topics or not isinstance(blob, bytes) or not isinstance(stamp, int):
                stats.skip("bad row", f"{path.name}: row {read} has no known topic, stamp or data")
                continue
            topic, msgtype = topics[tid]
            yield RawMessage(topic, msgtype, stamp, blob, False)
    finally:
        db.close()


def recover(path: Path, stats: BagStats, why: str) -> list[RawMessage]:
    """The messages of a bag that rosbags cannot (or must not) read, by the record scan of its storage
    file; LogFormatError naming the bag when there is no storage file the scans know."""
    files = storage_files(path) if path.exists() else []
    if not files:
        raise LogFormatError(f"{path}: rosbags cannot read this bag ({why}) and it holds no .mcap or .db3 file")
    out: list[RawMessage] = []
    stats.skip("damaged index", f"{path.name}: {why}; read again by the record scan")
    for f in files:
        if f.suffix == ".mcap":
            stats.reader = f"record scan of {f.name} without its summary ({why})"
            out += scan_mcap_records(f, stats)
        elif f.suffix == ".db3":
            stats.reader = f"sqlite3 read of {f.name} without metadata.yaml ({why})"
            out += read_sqlite3_messages(f, stats)
        else:
            stats.reader = f"record scan without the index ({why})"
            out += scan_ros1_records(f, stats)
    return out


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


#: messages more than this far (s) from the bag's main stretch of stamps are damage (a flipped bit in a
#: stamp's seconds moves it by years, and a replay would then run through the gap tick by tick)
MAX_STAMP_GAP_S = 3600.0


def _drop_stamp_outliers(converted: list[tuple[str, Message]], stats: BagStats) -> list[tuple[str, Message]]:
    """``converted`` without the messages outside the longest stretch of stamps with no gap over
    MAX_STAMP_GAP_S (the stretch with the most laser scans, then the most messages); each dropped
    message is counted as a "stamp outlier". Order is kept."""
    if len(converted) < 2:
        return converted
    stamps = np.array([stamp_of(m) for _, m in converted])
    order = np.argsort(stamps, kind="stable")
    cuts = np.flatnonzero(np.diff(stamps[order]) > MAX_STAMP_GAP_S) + 1
    if cuts.size == 0:
        return converted
    groups = np.split(order, cuts)
    is_scan = np.array([isinstance(m, LaserScan) for _, m in converted])
    best = max(groups, key=lambda g: (int(is_scan[g].sum()), g.size))
    keep = np.zeros(len(converted), dtype=bool)
    keep[best] = True
    lo, hi = stamps[best].min(), stamps[best].max()
    for i in np.flatnonzero(~keep):
        topic, m = converted[i]
        stats.skip("stamp outlier", f"{topic}: stamp {stamp_of(m):.6f} is more than {MAX_STAMP_GAP_S:g} s outside "
                                    f"the bag's {lo:.6f}-{hi:.6f}")
    return [c for c, k in zip(converted, keep, strict=True) if k]


def _has_scan(raws: Sequence[RawMessage], scan_topic: str | None) -> bool:
    return any((r.topic == scan_topic) if scan_topic else (r.msgtype in LASER_TYPES) for r in raws)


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
    reader_error = check_layout(path)
    if reader_error is None:
        try:
            from rosbags.highlevel import AnyReader

            with AnyReader([path]) as reader:
                for c in reader.connections:
                    available[c.topic] = c.msgtype
                is_ros1 = reader.is2 is False if hasattr(reader, "is2") else path.is_file()
                raws = [RawMessage(c.topic, c.msgtype, ts, bytes(raw), bool(is_ros1))
                        for c, ts, raw in reader.messages()]
        except Exception as exc:  # rosbags, sqlite3, yaml and struct raise assorted errors on a damaged bag
            reader_error = f"rosbags: {_problem(exc)}"
            raws = None
    else:
        reader_error = f"damaged layout: {reader_error}"
    if raws is not None and not _has_scan(raws, scan_topic):
        # rosbags read it, but no laser message came out (a damaged connection or channel record):
        # the record scan may still find them
        scanned = BagStats()
        try:
            again = recover(path, scanned, "rosbags found no laser message")
        except LogFormatError:
            again = []
        if _has_scan(again, scan_topic):
            raws, stats = again, scanned
            available = {}
        else:
            stats.reader = f"rosbags, then {scanned.reader}"
            for problem in scanned.first_problems:
                stats.skip("no laser message", problem)
    if raws is None:
        raws = recover(path, stats, reader_error or "refused")
        available = {}
        if not raws:
            raise LogFormatError(f"{path}: damaged bag and no message could be recovered ({reader_error}; "
                                 f"{'; '.join(stats.first_problems[:2]) or 'nothing readable'})")
    if not available:
        for r in raws:
            available.setdefault(r.topic, r.msgtype)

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
    converted: list[tuple[str, Message]] = []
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
                                      f"decode as {raw.msgtype}: {_problem(exc)}")
            continue
        if message is None:
            continue
        stamp = stamp_of(message)
        if not math.isfinite(stamp):
            stats.skip("bad stamp", f"{raw.topic}: non-finite stamp")
            continue
        converted.append((raw.topic, message))
    for topic, message in _drop_stamp_outliers(converted, stats):
        stamp = stamp_of(message)
        if stamp < last.get(topic, -math.inf):
            stats.skip("time backwards", f"{topic}: stamp {stamp:.6f} before {last[topic]:.6f}")
            continue
        if isinstance(message, LaserScan) and not np.any(message.valid_mask):
            stats.skip("empty scan", f"{topic}: scan at {stamp:.6f} has no valid range")
            last[topic] = stamp
            continue
        last[topic] = stamp
        stats.messages[topic] += 1
        out.append(message)
    if not any(isinstance(m, LaserScan) for m in out):
        first = f"; first problem: {stats.first_problems[0]}" if stats.first_problems else ""
        raise LogFormatError(one_line(f"{path}: topic {scan!r} gave no usable scan ({stats.reader}; skipped: "
                                      f"{dict(stats.skipped) or 'nothing'}{first})"))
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
