"""CARMEN log parsing: real log, malformed lines (counted or strict errors), hypothesis fuzzing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import LaserScan, WheelOdometry
from trenchbot.plugins.sensors.replay.carmen import CarmenParser, ReplayCarmen, read_carmen


def flaser(n: int, t: float, ranges: list[float] | None = None, pose=(1.0, 2.0, 0.5)) -> str:
    r = ranges if ranges is not None else [1.0 + 0.01 * k for k in range(n)]
    body = " ".join(f"{v}" for v in r)
    x, y, th = pose
    return f"FLASER {n} {body} {x} {y} {th} {x} {y} {th} {t} host {t + 0.01}"


def test_the_mit_csail_log_parses_completely(shared_data: Path) -> None:
    records, stats = read_carmen(shared_data / "slam" / "mit-csail" / "mit-csail.clf")
    assert len(records) == 1988 and stats.messages["FLASER"] == 1988 and stats.warnings == 0
    scan = records[0].scan
    assert scan is not None and scan.ranges.size == 361
    assert scan.angle_min == pytest.approx(-math.pi / 2) and scan.angle_max == pytest.approx(math.pi / 2)
    assert not np.isnan(scan.ranges[scan.valid_mask]).any()
    assert np.isnan(scan.ranges).sum() > 0  # 81.91 m "no return" beams are invalid
    stamps = [r.stamp for r in records]
    assert stamps == sorted(stamps)


def test_malformed_lines_are_skipped_and_counted_with_their_line_numbers() -> None:
    lines = [
        "# comment",
        "PARAM robot_front_laser_max 81.9",
        flaser(5, 10.0),
        "FLASER 5 1.0 2.0",  # truncated
        "FLASER five 1 2 3 4 5 1 2 3 1 2 3 11 h 11",  # count not an integer
        flaser(5, 11.0).replace("1.02", "1.0x2"),  # not a number
        flaser(5, 12.0, pose=(float("nan"), 0.0, 0.0)),  # non-finite pose
        flaser(5, 9.0),  # time going backwards
        "FLASER 0 0 0 0 0 0 0 13.0 h 13.0",  # empty scan
        flaser(5, 14.0, ranges=[1.0, float("inf"), float("nan"), 2.0, 3.0]),  # bad ranges -> invalid beams
        "ODOM 1.0 2.0 0.1 0.5 0.0 0.0 15.0 host 15.0",
        "ODOM 1.0 2.0",  # truncated
    ]
    parser = CarmenParser(source="test.clf")
    records = list(parser.parse_lines(lines))
    skipped = dict(parser.stats.skipped)
    assert sorted(skipped) == [4, 5, 6, 7, 8, 9, 12]
    assert "truncated" in skipped[4] and "not an integer" in skipped[5] and "not a number" in skipped[6]
    assert "not finite" in skipped[7] and "backwards" in skipped[8] and "empty scan" in skipped[9]
    assert parser.stats.ignored_types["PARAM"] == 1
    scans = [r.scan for r in records if r.scan is not None]
    assert len(scans) == 2
    assert scans[1].valid_mask.tolist() == [True, False, False, True, True]
    assert parser.stats.invalid_ranges == 2
    assert records[-1].odometry is not None and records[-1].scan is None


def test_strict_mode_names_the_file_and_line() -> None:
    parser = CarmenParser(strict=True, source="bad.clf")
    with pytest.raises(LogFormatError, match=r"bad\.clf: line 2: FLASER truncated"):
        list(parser.parse_lines([flaser(3, 1.0), "FLASER 3 1 2"]))


def test_robotlaser1_lines_are_read() -> None:
    n = 4
    line = ("ROBOTLASER1 0 -1.5708 3.14159 0.0174 30.0 0.01 0 "
            f"{n} 1.0 2.0 40.0 3.0 0 0.1 0.0 0.2 1.0 2.0 0.3 0.5 0.1 0.2 0.2 0.0 42.0 host 42.0")
    records = list(CarmenParser().parse_lines([line]))
    scan = records[0].scan
    assert scan is not None and scan.ranges.size == n and scan.header.stamp == 42.0
    assert scan.valid_mask.tolist() == [True, True, False, True]  # 40 m > max range 30 m
    assert records[0].odometry is not None and records[0].odometry.pose.x == 1.0


def test_a_log_without_scans_is_a_clear_error(tmp_path: Path) -> None:
    log = tmp_path / "empty.clf"
    log.write_text("# nothing\nODOM 1 2 3 0 0 0 5.0 h 5.0\nFLASER 3 1 2\n")
    with pytest.raises(LogFormatError, match=r"no laser scan .* line 3"):
        read_carmen(log)
    with pytest.raises(LogFormatError, match="cannot read"):
        read_carmen(tmp_path / "missing.clf")


def test_replay_device_is_finite_rebased_and_in_order(tmp_path: Path) -> None:
    log = tmp_path / "a.clf"
    log.write_text("\n".join(flaser(5, 100.0 + k * 0.2) for k in range(5)) + "\n")
    dev = ReplayCarmen({"path": str(log)}, context=RuntimeContext())
    dev.setup()
    assert dev.finite and not dev.finished() and dev.time_offset == 100.0
    first = dev.read(0.25)
    assert [type(m) for m in first] == [WheelOdometry, LaserScan, WheelOdometry, LaserScan]
    assert dev.read(0.25) == []
    rest = dev.read(10.0)
    assert len(rest) == 6 and dev.finished()
    dev.close()
    empty = ReplayCarmen({}, context=RuntimeContext())
    empty.setup()
    assert empty.finished()
    empty.close()


line_tokens = st.lists(
    st.one_of(st.sampled_from(["FLASER", "ODOM", "ROBOTLASER1", "nan", "inf", "-1", "0", "361", "1e308", "#"]),
              st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-5, 400).map(str),
              st.text(alphabet="abc.-eE+0123456789 \t", max_size=8)),
    max_size=40,
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(line_tokens.map(" ".join), max_size=12))
def test_fuzzed_lines_never_crash_the_parser(lines: list[str]) -> None:
    parser = CarmenParser()
    records = list(parser.parse_lines(lines))
    for rec in records:
        assert math.isfinite(rec.stamp)
        if rec.scan is not None:
            assert rec.scan.ranges.size > 0
            r = rec.scan.ranges[rec.scan.valid_mask]
            assert np.all(np.isfinite(r))
    strict = CarmenParser(strict=True)
    try:
        list(strict.parse_lines(lines))
    except LogFormatError as exc:
        assert "line " in str(exc)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 80.0, allow_nan=False), min_size=1, max_size=50), st.floats(0, 1e9))
def test_well_formed_flaser_lines_round_trip(ranges: list[float], stamp: float) -> None:
    rec = next(iter(CarmenParser().parse_lines([flaser(len(ranges), stamp, ranges)])))
    assert rec.scan is not None and rec.scan.header.stamp == pytest.approx(stamp)
    np.testing.assert_allclose(rec.scan.ranges, np.array(ranges, dtype=np.float32))
