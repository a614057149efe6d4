"""ROS 2 bags from ``trenchbot sim record``: topics, rates, shapes, determinism."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from trenchbot.core.cli import main
from trenchbot.sim.record import record

TS = get_typestore(Stores.ROS2_JAZZY)


def read_bag(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=TS) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rec") / "bag"
    result = record("straight-10", 3.0, path, depth_rate=10, seed=3)
    return path, result.as_dict()


def test_bag_has_every_stream_at_its_rate(bag):
    path, summary = bag
    topics = read_bag(path)
    duration = 3.0
    expected = {"/scan": 10, "/imu": 200, "/depth/image_raw": 10, "/depth/camera_info": 10, "/odom": 50,
                "/ground_truth/pose": 50, "/ir/image_raw": 2, "/env/temperature": 1, "/env/humidity": 1,
                "/env/gas/ch4": 1, "/env/gas/o2": 1, "/env/water_depth": 1}
    for topic, rate in expected.items():
        assert len(topics[topic]) == round(rate * duration), topic
        stamps = np.array([s for s, _ in topics[topic]]) / 1e9
        if len(stamps) > 1:
            np.testing.assert_allclose(np.diff(stamps), 1 / rate, atol=1e-6)
    scan = topics["/scan"][0][1]
    assert scan.ranges.size == 720 and scan.header.frame_id == "laser"
    assert scan.angle_increment == pytest.approx(np.radians(0.5))
    assert np.isfinite(scan.ranges).sum() > 600
    img = topics["/depth/image_raw"][0][1]
    assert (img.height, img.width, img.encoding) == (240, 320, "16UC1")
    depth_mm = np.frombuffer(bytes(img.data), dtype="<u2").reshape(240, 320)
    assert (depth_mm > 0).mean() > 0.5 and depth_mm.max() <= 8000
    info = topics["/depth/camera_info"][0][1]
    assert info.k[0] > 0 and info.width == 320
    imu = topics["/imu"][0][1]
    assert imu.linear_acceleration.z == pytest.approx(9.8, abs=0.5)
    gt = topics["/ground_truth/pose"][-1][1]
    assert gt.header.frame_id == "world"
    assert gt.pose.position.x > 1.3  # it drove
    odom = topics["/odom"][-1][1]
    assert odom.child_frame_id == "base_link" and odom.pose.pose.position.x > 0.3
    assert summary["messages"]["/imu"] == 600


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.iterdir()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def test_same_seed_gives_bit_identical_bags(tmp_path):
    bags = {}
    for name, seed in (("a", 11), ("b", 11), ("c", 12)):
        path = tmp_path / name / "bag"  # same folder name: the MCAP records its file name
        record("straight-10", 1.5, path, depth_rate=10, seed=seed)
        bags[name] = path
    assert _digest(bags["a"]) == _digest(bags["b"])
    assert _digest(bags["a"]) != _digest(bags["c"])


def test_cli_record_and_snapshot(tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["sim", "record", "--world", "straight-10", "--duration", "1", "--depth-rate", "10",
                 "--no-ir", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["messages"]["/scan"] == 10
    assert "/ir/image_raw" not in summary["messages"]
    snap = tmp_path / "snap.json"
    png = tmp_path / "snap.png"
    assert main(["sim", "snapshot", "--world", "straight-10", "--at", "3,0,0", "--pitch", "5",
                 "--out", str(snap), "--png", str(png)]) == 0
    data = json.loads(snap.read_text())
    assert len(data["scan"]["ranges"]) == 720
    assert data["depth"]["width"] == 320 and data["depth"]["height"] == 240
    assert data["pose"]["pitch_deg"] == pytest.approx(5.0)
    assert png.stat().st_size > 10_000
    assert main(["sim", "snapshot", "--world", "straight-10", "--at", "3;0", "--out", str(snap)]) == 2
    assert main(["sim", "record", "--world", "straight-10", "--duration", "-1", "--out", str(tmp_path / "x")]) == 2
