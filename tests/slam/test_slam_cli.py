"""``trenchbot slam`` end to end on a prefix of the MIT CSAIL log, on bags, and on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from trenchbot.core.cli import main
from trenchbot.core.mapio import load_map
from trenchbot.plugins.slam.evaluation import read_relations, read_tum

PREFIX_SCANS = 260


@pytest.fixture(scope="module")
def mit_prefix(tmp_path_factory: pytest.TempPathFactory, shared_data: Path) -> tuple[Path, Path]:
    """The first PREFIX_SCANS scans of the MIT CSAIL log and the relations inside them."""
    src = shared_data / "slam" / "mit-csail"
    lines = (src / "mit-csail.clf").read_text().splitlines()
    kept, scans = [], 0
    for line in lines:
        if line.startswith("FLASER"):
            scans += 1
            if scans > PREFIX_SCANS:
                break
        kept.append(line)
    folder = tmp_path_factory.mktemp("mit")
    log = folder / "prefix.clf"
    log.write_text("\n".join(kept) + "\n")
    last = float(kept[-1].split()[-3])
    rel = [r for r in (src / "mit-csail.relations").read_text().splitlines()
           if r.strip() and max(float(r.split()[0]), float(r.split()[1])) <= last + 1e-6]
    relations = folder / "prefix.relations"
    relations.write_text("\n".join(rel) + "\n")
    return log, relations


def test_slam_command_writes_every_output_for_a_carmen_prefix(mit_prefix, tmp_path: Path) -> None:
    log, relations = mit_prefix
    out = tmp_path / "run"
    assert main(["slam", str(log), "--relations", str(relations), "--out", str(out), "--quiet"]) == 0
    for name in ("trajectory.tum", "map.pgm", "map.yaml", "metrics.json", "profile.yaml"):
        assert (out / name).is_file(), name
    stamps, _ = read_tum(out / "trajectory.tum")
    assert len(stamps) == PREFIX_SCANS  # a pose for every input scan, at its original stamp
    assert stamps[0] == pytest.approx(1134864629.895182)
    grid = load_map(out / "map.yaml")
    assert (grid.data == 100).sum() > 500 and (grid.data == 0).sum() > 5000
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["slam"] == "adaptive" and metrics["trajectory_poses"] == PREFIX_SCANS
    sm = metrics["slam_metrics"]
    for key in ("scans", "keyframes", "failures", "degraded_spells", "loop_closures", "scan_time_ms"):
        assert key in sm
    assert sm["tilt_test"] is False
    assert any("tilt (AAE) test is skipped" in n for n in sm["notes"])
    rel = metrics["relations"]
    assert rel["matched"] == len(read_relations(relations).t1) > 100
    # the prefix is the cluttered start room with fast turns; Cartographer's whole-log figures are 0.0319 / 0.369
    assert rel["trans_mean_m"] < 0.04 and rel["rot_mean_deg"] < 0.6


def test_baselines_run_on_the_same_prefix(mit_prefix, tmp_path: Path) -> None:
    log, relations = mit_prefix
    scores = {}
    for name in ("fixed-keyframe", "kiss-icp", "dead-reckoning"):
        out = tmp_path / name
        assert main(["slam", str(log), "--slam", name, "--relations", str(relations), "--out", str(out), "-q"]) == 0
        scores[name] = json.loads((out / "metrics.json").read_text())["relations"]["rot_mean_deg"]
        assert len(read_tum(out / "trajectory.tum")[0]) == PREFIX_SCANS
    # raw odometry turns badly on this log (1.7 deg median error per relation); registration fixes it
    assert scores["dead-reckoning"] > 2 * scores["fixed-keyframe"]
    assert np.isfinite(scores["kiss-icp"])


def test_bad_input_gives_one_line_and_exit_status_2(tmp_path: Path, capsys) -> None:
    assert main(["slam", str(tmp_path / "missing.clf"), "--out", str(tmp_path / "o")]) == 2
    assert "no such log" in capsys.readouterr().err
    empty = tmp_path / "empty.clf"
    empty.write_text("FLASER 3 1 2\n")
    assert main(["slam", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "line 1" in capsys.readouterr().err
    assert main(["slam", str(empty), "--slam", "no-such-slam", "--out", str(tmp_path / "o")]) == 2


def test_malformed_lines_are_counted_in_the_metrics(mit_prefix, tmp_path: Path) -> None:
    log, _ = mit_prefix
    lines = log.read_text().splitlines()[:60]
    lines.insert(20, "FLASER 361 1.0 2.0 garbage")
    lines.insert(30, lines[29].replace("FLASER 361", "FLASER 361 nan", 1)[:200])
    bad = tmp_path / "bad.clf"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "o"
    assert main(["slam", str(bad), "--out", str(out), "-q"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["input"]["skipped_lines"] == 2
    assert metrics["trajectory_poses"] == metrics["scans_in_log"]


def test_cartographer_bag_runs_to_the_end_with_imu_coupling(shared_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "carto"
    bag = shared_data / "rosbags" / "cartographer_ros_b0-2014-07-21-12-42-53-tiny.bag"
    assert main(["slam", str(bag), "--out", str(out), "-q", "--set", "robot.sensors.lidar.x=0.1007",
                 "--set", "robot.sensors.lidar.z=1.2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    sm = metrics["slam_metrics"]
    assert metrics["status"] == "completed" and metrics["trajectory_poses"] == 222
    assert sm["imu_used"] and sm["tilt_test"] and sm["imu_factors"] >= 1
    assert sm["tilt_failures"] > 0  # a hand-carried backpack tilts past 5 deg
    stamps, poses = read_tum(out / "trajectory.tum")
    assert np.all(np.isfinite(poses)) and np.all(np.diff(stamps) > 0)


def test_a_wrong_topic_name_lists_the_candidates(shared_data: Path, tmp_path: Path, capsys) -> None:
    bag = shared_data / "rosbags" / "cartographer_ros_b0-2014-07-21-12-42-53-tiny.bag"
    assert main(["slam", str(bag), "--scan-topic", "/scan", "--out", str(tmp_path / "o")]) == 2
    assert "scan candidates: horizontal_laser_2d" in capsys.readouterr().err
