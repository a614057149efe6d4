"""Fuzz the bag reader with damaged ROS 1 and ROS 2 bags (hypothesis), and ``trenchbot slam`` on them.

The bags are small cuts of the real ones in ../shared/data/rosbags (8 scans of the scan_tools demo
bag; 3 multi-echo scans and 20 IMU samples of the Cartographer bag, bz2 chunks), written again as a
ROS 1 bag and as ROS 2 bags (sqlite3 and MCAP, with their metadata.yaml). Each is truncated at any
byte, has bits flipped, or has one record length replaced. Properties: :func:`read_bag` returns
what is readable (damage counted and named in ``stats``) or raises one :class:`LogFormatError` line
naming the bag; nothing else escapes (rosbags, sqlite3, yaml, struct), no example hangs (a
pytest-timeout per test), and no example allocates more than 64 MB (a damaged length is checked
against the file's size before anything is read).
"""

from __future__ import annotations

import contextlib
import shutil
import struct
import subprocess
import sys
import tempfile
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import LaserScan, stamp_of
from trenchbot.plugins.sensors.replay.bag import BagStats, read_bag, scan_ros1_records

pytestmark = pytest.mark.timeout(300)

SCAN_TOOLS = "scan_tools_laser_scan_matcher_demo.bag"
CARTO = "cartographer_ros_b0-2014-07-21-12-42-53-tiny.bag"
MAX_PEAK_BYTES = 64 << 20
KINDS = ["ros1", "ros1-bz2", "db3", "db3-metadata", "mcap", "mcap-metadata"]


def _write_ros1(path: Path, messages: list[tuple[str, str, int, bytes]], *, bz2: bool, chunk: int) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    writer = Writer(path)
    if bz2:
        writer.set_compression(Writer.CompressionFormat.BZ2)
    writer.chunk_threshold = chunk
    with writer:
        conns: dict[str, object] = {}
        for topic, msgtype, stamp, raw in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], stamp, raw)


def _write_ros2(path: Path, messages: list[tuple[str, str, int, bytes]], storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns: dict[str, object] = {}
        for topic, msgtype, stamp, raw in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], stamp, ts.ros1_to_cdr(raw, msgtype))


def _restamp(message: tuple[str, str, int, bytes], stamp_ns: int) -> tuple[str, str, int, bytes]:
    """A ROS 1 message (header first: seq, sec, nsec) moved to ``stamp_ns``, bag time and header."""
    topic, msgtype, _, raw = message
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return topic, msgtype, stamp_ns, raw[:4] + struct.pack("<II", sec, nsec) + raw[12:]


@pytest.fixture(scope="module")
def bags(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The small bags, by kind (a ROS 2 kind is its folder)."""
    from rosbags.highlevel import AnyReader

    out = tmp_path_factory.mktemp("fuzz-bags")
    src = shared_data / "rosbags"
    scans = [(r.topic, r.msgtype, r.bag_time_ns, r.raw)
             for r in scan_ros1_records(src / SCAN_TOOLS, BagStats()) if r.topic == "/scan"][:8]
    carto: list[tuple[str, str, int, bytes]] = []
    wanted = {"horizontal_laser_2d": 3, "imu": 20}
    with AnyReader([src / CARTO]) as reader:
        conns = [c for c in reader.connections if c.topic in wanted]
        for c, stamp, raw in reader.messages(connections=conns):
            if sum(m[0] == c.topic for m in carto) < wanted[c.topic]:
                carto.append((c.topic, c.msgtype, stamp, bytes(raw)))
            if len(carto) == sum(wanted.values()):
                break
    _write_ros1(out / "scan.bag", scans, bz2=False, chunk=12_000)
    _write_ros1(out / "carto.bag", carto, bz2=True, chunk=20_000)
    imu = [_restamp(m, scans[0][2] + 20_000_000 * k) for k, m in enumerate(m for m in carto if m[0] == "imu")][:10]
    for storage in ("db3", "mcap"):
        _write_ros2(out / storage, scans + imu, "mcap" if storage == "mcap" else "sqlite3")
    paths = {"ros1": out / "scan.bag", "ros1-bz2": out / "carto.bag", "db3": out / "db3", "mcap": out / "mcap"}
    paths["db3-metadata"], paths["mcap-metadata"] = paths["db3"], paths["mcap"]
    for p in paths.values():
        size = sum(f.stat().st_size for f in ([p] if p.is_file() else p.iterdir()))
        assert size < 100_000
    return paths


def _target(kind: str, bag: Path) -> Path:
    """The file of ``bag`` that a damage of ``kind`` changes."""
    if bag.is_file():
        return bag
    if kind.endswith("-metadata"):
        return bag / "metadata.yaml"
    return next(f for f in bag.iterdir() if f.suffix in (".db3", ".mcap"))


def length_fields(data: bytes, kind: str) -> list[tuple[int, int]]:
    """(offset, width) of every record length field: ROS 1 header and data lengths of the top-level
    records; MCAP lengths of the top-level records and of the records inside uncompressed chunks."""
    out: list[tuple[int, int]] = []
    with contextlib.suppress(struct.error):  # an already damaged file: the fields found up to the damage
        if kind.startswith("ros1"):
            pos = 13
            while pos + 8 <= len(data):
                hl = struct.unpack_from("<I", data, pos)[0]
                out += [(pos, 4), (pos + 4 + hl, 4)]
                pos += 8 + hl + struct.unpack_from("<I", data, pos + 4 + hl)[0]
        elif kind == "mcap":
            pos = 8
            while pos + 9 <= len(data):
                op, length = struct.unpack_from("<BQ", data, pos)
                out.append((pos + 1, 8))
                if op == 0x06:
                    body = pos + 9
                    clen = struct.unpack_from("<I", data, body + 28)[0]
                    if clen == 0:  # uncompressed: its records are in the file as they are
                        inner = body + 32 + 8
                        end = min(len(data), inner + struct.unpack_from("<Q", data, body + 32)[0])
                        while inner + 9 <= end:
                            out.append((inner + 1, 8))
                            inner += 9 + struct.unpack_from("<Q", data, inner + 1)[0]
                pos += 9 + length
    return out


@dataclass(frozen=True)
class Damage:
    """``cut``: keep the first ``at`` bytes (modulo the size + 1); ``flip``: xor the byte at ``at``
    with ``value``; ``length``: write ``value`` into record length field number ``at`` (a flip where
    the file has no length fields)."""

    mode: str
    at: int
    value: int

    def apply(self, data: bytes, kind: str) -> bytes:
        buf = bytearray(data)
        fields = length_fields(data, kind) if self.mode == "length" else []
        if self.mode == "cut":
            return bytes(buf[: self.at % (len(buf) + 1)])
        if fields:
            off, width = fields[self.at % len(fields)]
            buf[off : off + width] = (self.value % (1 << (8 * width))).to_bytes(width, "little")
        elif buf:
            buf[self.at % len(buf)] ^= (self.value % 255) + 1
        return bytes(buf)


damages = st.builds(Damage, st.sampled_from(["cut", "flip", "length"]), st.integers(0, 1 << 20),
                    st.sampled_from([0, 1, 0xFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 40, 1 << 62]) | st.integers(0, 1 << 64))


def damaged_copy(bags: dict[str, Path], kind: str, damages_: list[Damage], folder: Path) -> Path:
    bag = bags[kind]
    dst = folder / bag.name
    if bag.is_file():
        shutil.copy(bag, dst)
    else:
        shutil.copytree(bag, dst)
    target = _target(kind, dst)
    data = target.read_bytes()
    for d in damages_:
        data = d.apply(data, kind)
    target.write_bytes(data)
    return dst


def check_read(path: Path) -> str:
    """Read a damaged bag; the properties of the module docstring. Returns what happened."""
    tracemalloc.start()
    try:
        try:
            contents = read_bag(path)
        except LogFormatError as exc:
            message = str(exc)
            assert "\n" not in message and str(path) in message, message
            return "error"
        finally:
            peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < MAX_PEAK_BYTES, f"{peak / 1e6:.0f} MB"
    scans = [m for m in contents.messages if isinstance(m, LaserScan)]
    assert scans and all(s.ranges.size > 0 for s in scans)
    stamps = [stamp_of(m) for m in contents.messages]
    assert stamps == sorted(stamps)
    stats = contents.stats
    assert bool(stats.skipped) == bool(stats.first_problems)
    assert all("\n" not in p for p in stats.first_problems)
    return "skipped" if stats.skipped else "read"


FUZZ = settings(max_examples=15, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(damage=st.lists(damages, min_size=1, max_size=3))
@example(damage=[Damage("cut", 1 << 20, 0)])  # not damaged: the whole file
@example(damage=[Damage("length", 0, 0xFFFFFFFF)])  # ROS 1 header / MCAP header length: 4.3 GB allocated
@example(damage=[Damage("length", 0, 1 << 62)])  # MCAP: MemoryError from rosbags
@example(damage=[Damage("length", 3, 0xFFFFFFFF)])  # MCAP: a message inside the chunk, whole bag refused
@example(damage=[Damage("length", 1, 0xFFFFFFFF)])  # MCAP: schema in the chunk: "no usable scan", nothing named
@example(damage=[Damage("length", 12, 0x7FFFFFFF)])  # ROS 1 connection / MCAP summary record: 2 GB allocated
@example(damage=[Damage("cut", 30_000, 0)])  # MCAP cut before its footer: whole bag refused
@example(damage=[Damage("flip", 600, 0x55)])  # metadata.yaml not UTF-8: error without the file's name
@example(damage=[Damage("flip", 24665, 0x1F)])  # ROS 1: the last scan +17 years: `trenchbot slam` never ended
@example(damage=[Damage("flip", 3015, 0x7FFFFFFF)])  # db3: a topic name not UTF-8 (UnicodeDecodeError from sqlite3)
def test_damaged_bags_read_or_fail_with_one_named_error(bags: dict[str, Path], kind: str,
                                                       damage: list[Damage]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        check_read(damaged_copy(bags, kind, damage, Path(tmp)))


@pytest.mark.parametrize(("kind", "index", "value"), [
    ("ros1", 0, 0xFFFFFFFF), ("ros1", 4, 0xFFFFFFFF), ("ros1-bz2", 0, 0x7FFFFFFF),
    ("mcap", 0, 1 << 62), ("mcap", 0, 0xFFFFFFFF), ("mcap", 12, 0xFFFFFFFF),
])
def test_a_damaged_length_allocates_nothing_and_loses_little(bags: dict[str, Path], tmp_path: Path, kind: str,
                                                             index: int, value: int) -> None:
    path = damaged_copy(bags, kind, [Damage("length", index, value)], tmp_path)
    assert check_read(path) in ("read", "skipped")
    contents = read_bag(path)
    scans = [m for m in contents.messages if isinstance(m, LaserScan)]
    assert len(scans) >= (7 if kind != "ros1-bz2" else 2)


def test_a_message_length_inside_an_mcap_chunk_costs_that_message_only(bags: dict[str, Path],
                                                                        tmp_path: Path) -> None:
    data = _target("mcap", bags["mcap"]).read_bytes()
    fields = length_fields(data, "mcap")
    inner = [k for k, (off, _) in enumerate(fields) if data[off - 1] == 0x05 and 100 < off < 27_000]
    assert len(inner) >= 3
    for k in inner[:3]:
        with tempfile.TemporaryDirectory() as tmp:
            path = damaged_copy(bags, "mcap", [Damage("length", k, 0xFFFFFFFF)], Path(tmp))
            contents = read_bag(path)
            assert sum(isinstance(m, LaserScan) for m in contents.messages) == 7
            assert contents.stats.skipped["corrupt bytes"] == 1
            assert contents.stats.first_problems[-1].startswith("mcap.mcap chunk@43: record 0x05 at byte")


@pytest.mark.parametrize("cut", [0.5, 0.9, 0.98])
def test_a_truncated_mcap_gives_the_messages_before_the_cut(bags: dict[str, Path], tmp_path: Path,
                                                            cut: float) -> None:
    mcap = _target("mcap", bags["mcap"])
    path = damaged_copy(bags, "mcap", [Damage("cut", int(mcap.stat().st_size * cut), 0)], tmp_path)
    contents = read_bag(path)
    assert contents.stats.reader.startswith("record scan of mcap.mcap without its summary")
    assert contents.stats.skipped["damaged index"] == 1
    n = sum(isinstance(m, LaserScan) for m in contents.messages)
    assert n >= (3 if cut == 0.5 else 7)


def test_a_damaged_metadata_yaml_is_read_around(bags: dict[str, Path], tmp_path: Path) -> None:
    for kind in ("db3-metadata", "mcap-metadata"):
        folder = tmp_path / kind
        folder.mkdir()
        path = damaged_copy(bags, kind, [Damage("cut", 40, 0)], folder)
        contents = read_bag(path)
        assert sum(isinstance(m, LaserScan) for m in contents.messages) == 8
        assert contents.stats.skipped["damaged index"] == 1
        assert "metadata.yaml" in contents.stats.first_problems[0]


# --------------------------------------------------------------------------- trenchbot slam on each kind

SLAM_CASES = {
    "ros1 cut": ("ros1", [Damage("cut", 20_000, 0)], 0),
    "ros1 bits flipped": ("ros1", [Damage("flip", 5_000, 0x10), Damage("flip", 15_000, 0x01)], 0),
    "ros1 length": ("ros1", [Damage("length", 0, 0xFFFFFFFF)], 0),
    "mcap cut": ("mcap", [Damage("cut", 28_000, 0)], 0),
    "mcap length": ("mcap", [Damage("length", 3, 0xFFFFFFFF)], 0),
    "db3 metadata damaged": ("db3-metadata", [Damage("cut", 40, 0)], 0),
    "db3 cut to nothing": ("db3", [Damage("cut", 100, 0)], 2),
}


def _stamp_flip(bags: dict[str, Path], scan: int) -> Damage:
    """Flip bit 29 of scan number ``scan``'s header seconds in the ROS 1 bag (+17 years)."""
    data = bags["ros1"].read_bytes()
    raws = [r.raw for r in scan_ros1_records(bags["ros1"], BagStats())]
    at = data.index(raws[scan]) + 7  # the high byte of the seconds
    return Damage("flip", at, 0x1F)  # xor 0x20


def test_a_stamp_moved_by_years_is_dropped_not_replayed(bags: dict[str, Path], tmp_path: Path) -> None:
    assert _stamp_flip(bags, 7).at == 24665  # the @example above damages the same byte
    for scan in (0, 3, 7):
        with tempfile.TemporaryDirectory() as tmp:
            contents = read_bag(damaged_copy(bags, "ros1", [_stamp_flip(bags, scan)], Path(tmp)))
        assert len(contents.messages) == 7 and contents.stats.skipped == {"stamp outlier": 1}
        stamps = [stamp_of(m) for m in contents.messages]
        assert stamps[-1] - stamps[0] < 1.0


@pytest.mark.parametrize("case", [*SLAM_CASES, "ros1 stamp flipped"])
def test_trenchbot_slam_on_a_damaged_bag(bags: dict[str, Path], tmp_path: Path, case: str) -> None:
    kind, damage, status = SLAM_CASES.get(case) or ("ros1", [_stamp_flip(bags, 7)], 0)
    path = damaged_copy(bags, kind, damage, tmp_path)
    done = subprocess.run([sys.executable, "-m", "trenchbot.core.cli", "slam", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == status, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    if status:
        assert done.stderr.strip().startswith("error:") and str(path) in " ".join(done.stderr.split())
    else:
        assert (tmp_path / "out" / "trajectory.tum").is_file()
        if case != "ros1 bits flipped":
            assert "input problems" in done.stdout
