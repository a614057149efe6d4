"""CARMEN input that used to give a silently wrong result: field counts against the declared beam
count, and logs with no usable scan (issue 23)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import LogFormatError
from trenchbot.plugins.sensors.replay.carmen import CarmenParser, read_carmen


def flaser_line(declared: int, values: int, t: float, *, value: float = 1.5, host: bool = True) -> str:
    ranges = " ".join(f"{value + 0.001 * k:.3f}" for k in range(values))
    tail = f"0.5 0.25 0.1 0.5 0.25 0.1 {t}" + (f" host {t + 0.01}" if host else "")
    return f"FLASER {declared} {ranges} {tail}".replace("  ", " ")


@pytest.mark.parametrize(("declared", "values"), [(360, 361), (361, 360), (5, 7), (5, 3), (100, 102), (1, 2)])
def test_a_field_count_that_does_not_match_the_declared_beams_is_a_counted_named_warning(declared: int,
                                                                                       values: int) -> None:
    lines = [flaser_line(declared, declared, 1.0), flaser_line(declared, values, 2.0), flaser_line(declared, declared, 3.0)]
    parser = CarmenParser(source="x.clf")
    records = list(parser.parse_lines(lines))
    assert [r.stamp for r in records] == [1.0, 3.0]
    assert [n for n, _ in parser.stats.skipped] == [2]
    why = parser.stats.skipped[0][1]
    assert f"declares {declared} readings" in why or "truncated" in why
    assert parser.stats.field_count_mismatches + ("truncated" in why) == 1
    assert parser.stats.summary()["skipped_lines"] == 1
    with pytest.raises(LogFormatError, match=r"x\.clf: line 2: FLASER"):
        list(CarmenParser(strict=True, source="x.clf").parse_lines(lines))


def test_the_issue_case_360_declared_361_given_no_longer_reads_the_pose_from_ranges() -> None:
    lines = [flaser_line(360, 361, 10.0 + k) for k in range(20)]
    parser = CarmenParser()
    assert list(parser.parse_lines(lines)) == []
    assert parser.stats.field_count_mismatches == 20
    assert all("declares 360 readings but has 372 fields" in why for _, why in parser.stats.skipped)
    assert not any("backwards" in why for _, why in parser.stats.skipped)


def test_the_older_format_without_host_and_logger_stamp_is_still_read() -> None:
    rec = next(iter(CarmenParser().parse_lines([flaser_line(4, 4, 7.0, host=False)])))
    assert rec.scan is not None and rec.scan.ranges.size == 4 and rec.stamp == 7.0


def test_odom_with_extra_or_missing_trailing_fields_is_refused() -> None:
    parser = CarmenParser()
    lines = ["ODOM 1 2 0.1 0 0 0 5.0 host 5.0", "ODOM 1 2 0.1 0 0 0 6.0 host", "ODOM 1 2 0.1 0 0 0 7.0 h 7.0 9",
             "ODOM 1 2 0.1 0 0 0 8.0"]
    records = list(parser.parse_lines(lines))
    assert [r.stamp for r in records] == [5.0, 8.0]
    assert [n for n, _ in parser.stats.skipped] == [2, 3]
    assert parser.stats.field_count_mismatches == 2


def test_robotlaser1_with_a_wrong_reading_count_is_refused() -> None:
    good = ("ROBOTLASER1 0 -1.5708 3.14159 0.0174 30.0 0.01 0 "
            "4 1.0 2.0 3.0 3.0 0 0.1 0.0 0.2 1.0 2.0 0.3 0.5 0.1 0.2 0.2 0.0 42.0 host 42.0")
    bad = good.replace(" 0 4 1.0", " 0 3 1.0")
    parser = CarmenParser()
    records = list(parser.parse_lines([good, bad]))
    assert len(records) == 1 and parser.stats.field_count_mismatches == 1
    assert "ROBOTLASER1 declares 3 readings" in parser.stats.skipped[0][1]


@pytest.mark.parametrize("value", ["nan", "inf", "-1.0", "81.91", "100.0"])
def test_a_log_with_no_usable_scan_is_an_error(tmp_path: Path, value: str) -> None:
    log = tmp_path / "dead.clf"
    lines = [f"FLASER 5 {' '.join([value] * 5)} 0 0 0 0 0 0 {1.0 + 0.1 * k} host {1.0 + 0.1 * k}" for k in range(30)]
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match=r"dead\.clf: no usable laser scan: none of its 30 scans"):
        read_carmen(log)
    # one valid beam anywhere is enough to replay the log
    lines[17] = lines[17].replace(f"FLASER 5 {value}", "FLASER 5 2.0", 1)
    log.write_text("\n".join(lines) + "\n")
    records, stats = read_carmen(log)
    assert len(records) == 30 and stats.scans_without_returns == 29


def test_a_log_whose_every_line_is_mis_declared_is_an_error(tmp_path: Path) -> None:
    log = tmp_path / "shifted.clf"
    log.write_text("\n".join(flaser_line(360, 361, 1.0 + k) for k in range(5)) + "\n")
    with pytest.raises(LogFormatError, match=r"no laser scan .* line 1: FLASER declares 360 readings"):
        read_carmen(log)


def test_slam_on_an_all_nan_log_is_a_bad_input_error(tmp_path: Path) -> None:
    from trenchbot.plugins.slam.cli import run_log

    log = tmp_path / "nan.clf"
    log.write_text("\n".join(f"FLASER 181 {' '.join(['nan'] * 181)} 0 0 0 {0.01 * k} 0 0 {1.0 + 0.2 * k} h 0"
                             for k in range(40)) + "\n")
    with pytest.raises(LogFormatError, match="no usable laser scan") as info:
        run_log(log, out=tmp_path / "out")
    assert info.value.exit_code == 2
    assert not (tmp_path / "out" / "trajectory.tum").exists()


def test_the_mit_csail_log_has_no_field_count_problem(shared_data: Path) -> None:
    records, stats = read_carmen(shared_data / "slam" / "mit-csail" / "mit-csail.clf")
    assert len(records) == 1988 and stats.field_count_mismatches == 0 and stats.scans_without_returns == 0
    assert all(r.scan is not None and r.scan.ranges.size == 361 for r in records)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 60), st.integers(-3, 3), st.booleans(), st.floats(0.0, 1e6, allow_nan=False))
def test_declared_and_given_counts_either_agree_or_the_line_is_refused(n: int, extra: int, host: bool,
                                                                       t: float) -> None:
    given_values = max(0, n + extra)
    parser = CarmenParser()
    records = list(parser.parse_lines([flaser_line(n, given_values, t, host=host)]))
    if records:
        rec = records[0]
        assert rec.scan is not None and rec.scan.ranges.size == n == given_values
        assert rec.stamp == pytest.approx(t) and math.isfinite(rec.stamp)
        assert rec.odometry is not None and rec.odometry.pose.x == 0.5
        assert np.all(np.isfinite(rec.scan.ranges))
    else:
        assert len(parser.stats.skipped) == 1
        assert given_values != n or n == 0
