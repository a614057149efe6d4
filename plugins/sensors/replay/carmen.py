"""CARMEN log files (``.clf``, ``.log``): parser and the ``replay-carmen`` device.

Supported lines (CARMEN 0.7 ``logger`` format, one message per line, whitespace separated):

- ``FLASER n r_1..r_n x y theta odom_x odom_y odom_theta timestamp host logger_timestamp``: a
  front laser scan over 180 deg (first beam at -90 deg) and the robot's odometry at that time.
- ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
  n_rem rem_1..rem_k laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
  side_safety turn_axis timestamp host logger_timestamp``.
- ``ODOM x y theta tv rv accel timestamp host logger_timestamp``.

Comments (``#``), ``PARAM``, ``SYNC`` and other message types are skipped. A line that does not
parse (truncated, non-numeric, non-finite pose, time going backwards, an empty scan, or a field
count that does not match its declared number of readings) is skipped and counted, with its line
number, in :class:`CarmenStats`; with ``strict=True`` it raises a
:class:`~trenchbot.core.errors.LogFormatError` naming the file and line instead.

Field counts are exact: after the readings (and remissions) a line holds its numeric fields and
then either ``host logger_timestamp`` or nothing (the older format without them). A FLASER line
that declares 360 readings but carries 361 values is therefore refused instead of reading its
pose and stamp from range values. :func:`read_carmen` raises when the log holds no laser scan, or
no scan with at least one valid range (an all-NaN log).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import Header, LaserScan, Message, Pose2D, WheelOdometry
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.replay.playback import Playback, shift_stamp

#: Range value CARMEN writes for "no return" on SICK scanners (81.91 m); anything at or above
#: ``no_return_m`` is marked invalid (nan).
DEFAULT_NO_RETURN_M = 81.0


class _BadLine(Exception):
    """Internal: one line failed to parse (message says why)."""


class _FieldCount(_BadLine):
    """Internal: the line's field count does not match its declared number of readings."""


def _tail(tokens: Sequence[str], start: int, numeric: int, kind: str, n: int, what: str) -> list[str]:
    """The ``numeric`` fields after the readings; the line may end there or carry ``host logger_timestamp``
    (a host name, which is not a number, then a number).

    Any other number of trailing fields, or a line that ends in a non-number where its logger
    timestamp (or, in the older format, its stamp) belongs, means the declared count ``n`` does
    not match the line: :class:`_FieldCount` with both counts.
    """
    rest = len(tokens) - start
    if rest == numeric + 2 and not _is_float(tokens[-2]) and _is_float(tokens[-1]):
        return list(tokens[start : start + numeric])
    if rest == numeric and all(_is_float(t) for t in tokens[start:]):
        return list(tokens[start:])
    if rest < numeric:
        raise _BadLine(f"{kind} truncated: {len(tokens)} fields, needs {start + numeric} for {n} {what}")
    raise _FieldCount(
        f"{kind} declares {n} {what} but has {len(tokens)} fields: expected {start + numeric} numeric fields, "
        f"or {start + numeric + 2} ending in a host name and a numeric logger timestamp"
    )


@dataclass
class CarmenStats:
    """What the parser saw: counts per message type and every skipped line (line number, reason)."""

    lines: int = 0
    messages: Counter[str] = field(default_factory=Counter)
    skipped: list[tuple[int, str]] = field(default_factory=list)
    ignored_types: Counter[str] = field(default_factory=Counter)
    invalid_ranges: int = 0
    #: lines whose number of fields does not match their declared number of readings
    field_count_mismatches: int = 0
    #: scans read whose every range is invalid (NaN, inf, negative or at least ``no_return_m``)
    scans_without_returns: int = 0

    @property
    def warnings(self) -> int:
        return len(self.skipped)

    def summary(self) -> dict[str, object]:
        return {
            "lines": self.lines,
            "messages": dict(self.messages),
            "skipped_lines": len(self.skipped),
            "first_skipped": [f"line {n}: {why}" for n, why in self.skipped[:5]],
            "ignored_types": dict(self.ignored_types),
            "non_finite_ranges": self.invalid_ranges,
            "field_count_mismatches": self.field_count_mismatches,
            "scans_without_returns": self.scans_without_returns,
        }


@dataclass(slots=True)
class CarmenRecord:
    """One parsed line: the scan (if any) and the odometry it carries (if any)."""

    stamp: float
    line: int
    scan: LaserScan | None = None
    odometry: WheelOdometry | None = None


def _floats(tokens: Sequence[str], what: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        bad = next((t for t in tokens if not _is_float(t)), "?")
        raise _BadLine(f"{what}: {bad[:20]!r} is not a number") from None


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _count(tokens: Sequence[str], index: int, what: str) -> int:
    if index >= len(tokens):
        raise _BadLine(f"truncated before {what}")
    token = tokens[index]
    try:
        value = int(token)
    except ValueError:
        raise _BadLine(f"{what} {token[:20]!r} is not an integer") from None
    if value < 0 or value > 100_000:
        raise _BadLine(f"{what} {value} out of range")
    return value


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(values)):
        raise _BadLine(f"{what} is not finite")
    return values


class CarmenParser:
    """Turns CARMEN log lines into :class:`CarmenRecord` objects (see the module docstring)."""

    def __init__(self, *, no_return_m: float = DEFAULT_NO_RETURN_M, strict: bool = False, source: str = "<log>"):
        self.no_return_m = no_return_m
        self.strict = strict
        self.source = source
        self.stats = CarmenStats()
        self._last_stamp = -math.inf

    def parse_lines(self, lines: Iterator[str] | Sequence[str]) -> Iterator[CarmenRecord]:
        for number, line in enumerate(lines, start=1):
            self.stats.lines += 1
            try:
                record = self.parse_line(line, number)
            except _BadLine as exc:
                if isinstance(exc, _FieldCount):
                    self.stats.field_count_mismatches += 1
                self._skip(number, str(exc))
                continue
            if record is None:
                continue
            if record.stamp < self._last_stamp:
                self._skip(number, f"time goes backwards ({record.stamp:.6f} < {self._last_stamp:.6f})")
                continue
            self._last_stamp = record.stamp
            yield record

    def _skip(self, number: int, why: str) -> None:
        if self.strict:
            raise LogFormatError(f"{self.source}: line {number}: {why}")
        self.stats.skipped.append((number, why))

    def parse_line(self, line: str, number: int = 0) -> CarmenRecord | None:
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            return None
        kind = tokens[0]
        if kind == "FLASER":
            record = self._flaser(tokens, number)
        elif kind == "ROBOTLASER1":
            record = self._robotlaser(tokens, number)
        elif kind == "ODOM":
            record = self._odom(tokens, number)
        else:
            self.stats.ignored_types[kind] += 1
            return None
        self.stats.messages[kind] += 1
        return record

    # ------------------------------------------------------------------ message types

    def _ranges(self, values: np.ndarray) -> np.ndarray:
        bad = ~np.isfinite(values)
        self.stats.invalid_ranges += int(bad.sum())
        ranges = values.astype(np.float32)
        ranges[bad | (values >= self.no_return_m) | (values < 0)] = np.nan
        return ranges

    def _count_returns(self, scan: LaserScan) -> LaserScan:
        if not np.isfinite(scan.ranges).any():
            self.stats.scans_without_returns += 1
        return scan

    def _scan(self, stamp: float, ranges: np.ndarray, angle_min: float, fov: float, max_range: float) -> LaserScan:
        n = ranges.size
        if n == 0:
            raise _BadLine("empty scan (0 readings)")
        increment = fov / (n - 1) if n > 1 else 0.0
        return LaserScan(
            Header(stamp, "laser"),
            angle_min=angle_min,
            angle_max=angle_min + increment * (n - 1),
            angle_increment=increment,
            time_increment=0.0,
            scan_time=0.0,
            range_min=0.0,
            range_max=max_range,
            ranges=ranges,
        )

    def _flaser(self, tokens: list[str], number: int) -> CarmenRecord:
        n = _count(tokens, 1, "number of readings")
        tail = _tail(tokens, 2 + n, 7, "FLASER", n, "readings")
        values = _floats(tokens[2 : 2 + n], "range")
        pose = _finite(_floats(tail, "pose/odometry/timestamp"), "pose/odometry/timestamp")
        stamp = float(pose[6])
        scan = self._count_returns(self._scan(stamp, self._ranges(values), -math.pi / 2, math.pi, self.no_return_m - 1e-3))
        odom = WheelOdometry(Header(stamp, "odom"), Pose2D(pose[3], pose[4], pose[5]), 0.0, 0.0)
        return CarmenRecord(stamp, number, scan, odom)

    def _robotlaser(self, tokens: list[str], number: int) -> CarmenRecord:
        head = _finite(_floats(tokens[2:7], "laser header"), "laser header") if len(tokens) >= 9 else None
        if head is None:
            raise _BadLine("ROBOTLASER1 truncated in its header")
        start_angle, fov, _resolution, max_range, _accuracy = (float(v) for v in head)
        n = _count(tokens, 8, "number of readings")
        try:
            n_rem = _count(tokens, 9 + n, "number of remissions")
        except _BadLine as exc:
            if 9 + n >= len(tokens):
                raise
            raise _FieldCount(f"ROBOTLASER1 declares {n} readings but field {9 + n} after them is no remission "
                              f"count ({exc})") from None
        base = 10 + n + n_rem
        fields = _tail(tokens, base, 12, "ROBOTLASER1", n, f"readings and {n_rem} remissions")
        values = _floats(tokens[9 : 9 + n], "range")
        tail = _finite(_floats(fields, "poses/timestamp"), "poses/timestamp")
        stamp = float(tail[11])
        limit = min(max_range, self.no_return_m - 1e-3) if max_range > 0 else self.no_return_m - 1e-3
        ranges = self._ranges(values)
        ranges[ranges > limit] = np.nan
        scan = self._count_returns(self._scan(stamp, ranges, start_angle, fov, limit))
        odom = WheelOdometry(Header(stamp, "odom"), Pose2D(tail[3], tail[4], tail[5]), float(tail[6]), float(tail[7]))
        return CarmenRecord(stamp, number, scan, odom)

    def _odom(self, tokens: list[str], number: int) -> CarmenRecord:
        if len(tokens) < 8:
            raise _BadLine(f"ODOM truncated: {len(tokens)} fields, needs 8")
        if len(tokens) not in (8, 10):
            raise _FieldCount(f"ODOM has {len(tokens)} fields: expected 8 or 10 (with host and logger timestamp)")
        values = _finite(_floats(tokens[1:8], "odometry"), "odometry")
        stamp = float(values[6])
        odom = WheelOdometry(Header(stamp, "odom"), Pose2D(values[0], values[1], values[2]), values[3], values[4])
        return CarmenRecord(stamp, number, None, odom)


def read_carmen(
    path: str | Path, *, strict: bool = False, no_return_m: float = DEFAULT_NO_RETURN_M
) -> tuple[list[CarmenRecord], CarmenStats]:
    """Every record of a CARMEN log, in file order, and the parse statistics.

    Raises :class:`LogFormatError` when the file cannot be read, holds no laser scan, or holds no
    usable scan (every scan without a single valid range: NaN, inf, negative or no return).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    parser = CarmenParser(no_return_m=no_return_m, strict=strict, source=str(path))
    records = list(parser.parse_lines(text.splitlines()))
    if not any(r.scan is not None for r in records):
        raise LogFormatError(
            f"{path}: no laser scan (FLASER / ROBOTLASER1) in {parser.stats.lines} lines"
            + (f"; first problem: line {parser.stats.skipped[0][0]}: {parser.stats.skipped[0][1]}"
               if parser.stats.skipped else "")
        )
    scans = [r.scan for r in records if r.scan is not None]
    if not any(np.isfinite(scan.ranges).any() for scan in scans):
        raise LogFormatError(
            f"{path}: no usable laser scan: none of its {len(scans)} scans has a valid range "
            f"(every range is NaN, inf, negative or at least the no-return {no_return_m:g} m)"
        )
    return records, parser.stats


class ReplayCarmen(Playback):
    """Replays a CARMEN log (FLASER, ROBOTLASER1, ODOM) as laser scans and wheel odometry."""

    name: ClassVar[str] = "replay-carmen"

    class Config(PluginConfig):
        path: str = Field("", description="the CARMEN log file; empty = nothing to replay")
        rebase_time: bool = Field(True, description="shift stamps so the log starts at t = 0 s")
        strict: bool = Field(False, description="raise on the first malformed line instead of skipping it")
        no_return_m: float = Field(DEFAULT_NO_RETURN_M, gt=0, description="ranges at or above this are no return")
        odometry: bool = Field(True, description="emit the odometry carried by laser lines and ODOM lines")

    config: Config

    def on_configure(self) -> None:
        self.messages: list[Message] = []
        self.time_offset = 0.0
        self.stats = CarmenStats()
        self._next = 0
        if not self.config.path:
            return
        records, self.stats = read_carmen(self.config.path, strict=self.config.strict, no_return_m=self.config.no_return_m)
        self.time_offset = records[0].stamp if self.config.rebase_time else 0.0
        out: list[Message] = []
        for rec in records:
            if rec.odometry is not None and self.config.odometry:
                out.append(shift_stamp(rec.odometry, self.time_offset))
            if rec.scan is not None:
                out.append(shift_stamp(rec.scan, self.time_offset))
        self.messages = out


PLUGINS = [ReplayCarmen]
