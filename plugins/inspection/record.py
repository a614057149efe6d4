"""The mission record: an append-only folder that a killed process leaves readable.

Layout of ``DIR/inspection/``::

    record.jsonl     one JSON object per line, written and flushed as it happens
    frames/          captured IR / HD / depth frames (PNG), named in ``frame`` lines
    map.npz          the latest SLAM map snapshot (replaced atomically: write, then rename)

Every line has ``type`` and ``t`` (run clock, s). Types: ``meta`` (first line: profile, route,
rules, grading), ``reading`` (quantity, value, unit, x, y, chainage_m, state), ``alarm`` (an
:class:`~trenchbot.plugins.inspection.alarms.AlarmEvent`), ``state`` (a mission transition:
``from``, ``to``, ``reason``), ``checkpoint``, ``frame`` (``kind``, ``file``, ``label``, ``max_c``),
``pose`` (x, y, yaw, chainage_m; decimated), ``sensors`` (the runtime's "waiting for sensors" state
entered or left: ``waiting``, ``inputs``, ``ages_s``, ``reason``), ``end`` (last line of a run that ended cleanly, with
its summary). Each write is flushed to the operating system at once, so a process killed with
SIGKILL loses nothing it had written; ``fsync_every_s`` also forces the bytes to disk that often
(power loss). :func:`read_record` tolerates a torn last line and reports it.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from trenchbot.core.errors import LogFormatError
from trenchbot.core.messages import OccupancyGrid

RECORD_DIR = "inspection"
RECORD_FILE = "record.jsonl"
MAP_FILE = "map.npz"
FRAMES_DIR = "frames"


def _clean(value: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "value") and isinstance(value.value, str):  # enums
        return value.value
    return value


class RecordWriter:
    """Appends lines to ``record.jsonl`` and files beside it. Thread-safe."""

    def __init__(self, folder: str | Path, *, fsync_every_s: float = 1.0) -> None:
        self.folder = Path(folder)
        self.frames_dir = self.folder / FRAMES_DIR
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / RECORD_FILE
        self._file: IO[str] | None = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - held open
        self._lock = threading.Lock()
        self._fsync_every = fsync_every_s
        self._last_sync = time.monotonic()
        self._frame_count = 0
        self.lines = 0

    def write(self, line_type: str, t: float, **fields: Any) -> None:
        line = json.dumps(_clean({"type": line_type, "t": t, **fields}), separators=(",", ":"), allow_nan=False)
        with self._lock:
            if self._file is None:
                return
            self._file.write(line + "\n")
            self._file.flush()
            self.lines += 1
            now = time.monotonic()
            if self._fsync_every > 0 and now - self._last_sync >= self._fsync_every:
                os.fsync(self._file.fileno())
                self._last_sync = now

    def save_frame(self, t: float, kind: str, rgb: np.ndarray, *, label: str = "", **fields: Any) -> str:
        """Write an RGB uint8 image as PNG, then its ``frame`` line; returns the file name."""
        import matplotlib.image

        with self._lock:
            self._frame_count += 1
            name = f"{self._frame_count:05d}-{kind}.png"
        tmp = self.frames_dir / f".{name}.tmp.png"
        matplotlib.image.imsave(tmp, rgb)
        os.replace(tmp, self.frames_dir / name)
        self.write("frame", t, kind=kind, file=f"{FRAMES_DIR}/{name}", label=label, **fields)
        return name

    def save_map(self, grid: OccupancyGrid) -> None:
        """Replace ``map.npz`` atomically with the grid."""
        tmp = self.folder / ".map.tmp.npz"
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                data=grid.data,
                resolution=np.float64(grid.resolution),
                origin=np.array([grid.origin.x, grid.origin.y, grid.origin.yaw]),
            )
        os.replace(tmp, self.folder / MAP_FILE)

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                self._file = None


@dataclass
class MissionRecord:
    """A record read back: lines by type, and whether the run ended cleanly."""

    folder: Path
    meta: dict[str, Any] = field(default_factory=dict)
    readings: list[dict[str, Any]] = field(default_factory=list)
    alarms: list[dict[str, Any]] = field(default_factory=list)
    states: list[dict[str, Any]] = field(default_factory=list)
    checkpoints: list[dict[str, Any]] = field(default_factory=list)
    frames: list[dict[str, Any]] = field(default_factory=list)
    poses: list[dict[str, Any]] = field(default_factory=list)
    sensors: list[dict[str, Any]] = field(default_factory=list)
    end: dict[str, Any] | None = None
    torn_last_line: bool = False
    bad_lines: list[int] = field(default_factory=list)
    other: list[dict[str, Any]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.end is not None

    @property
    def last_time(self) -> float:
        times = [x["t"] for lst in (self.readings, self.poses, self.states, self.alarms) for x in lst[-1:]]
        return max(times, default=0.0)

    def map(self) -> OccupancyGrid | None:
        path = self.folder / MAP_FILE
        if not path.is_file():
            return None
        from trenchbot.core.messages import Pose2D

        try:
            with np.load(path) as z:
                o = z["origin"]
                return OccupancyGrid(float(z["resolution"]), Pose2D(float(o[0]), float(o[1]), float(o[2])), z["data"])
        except Exception:  # a map that cannot be read only costs the map figure
            return None


_BUCKETS = {
    "meta": "meta",
    "reading": "readings",
    "alarm": "alarms",
    "state": "states",
    "checkpoint": "checkpoints",
    "frame": "frames",
    "pose": "poses",
    "sensors": "sensors",
}


def find_record(folder: str | Path) -> Path:
    """``folder/inspection/record.jsonl`` or ``folder/record.jsonl``; LogFormatError when neither exists."""
    folder = Path(folder)
    for candidate in (folder / RECORD_DIR / RECORD_FILE, folder / RECORD_FILE):
        if candidate.is_file():
            return candidate
    raise LogFormatError(
        f"{folder}: no mission record (expected {RECORD_DIR}/{RECORD_FILE}; was the inspection-monitor observer enabled?)"
    )


def read_record(folder: str | Path) -> MissionRecord:
    """Read a (possibly partial) record. A torn last line is dropped and flagged; a bad line
    elsewhere is skipped and listed in ``bad_lines``; a record without its meta line fails."""
    path = find_record(folder)
    rec = MissionRecord(folder=path.parent)
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    ends_clean = raw.endswith(b"\n")
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict) or "type" not in obj:
                raise ValueError("not an object with a 'type'")
        except (ValueError, UnicodeDecodeError):
            if number == len(lines) and not ends_clean:
                rec.torn_last_line = True
            else:
                rec.bad_lines.append(number)
            continue
        kind = obj["type"]
        if kind == "meta":
            rec.meta = obj
        elif kind == "end":
            rec.end = obj
        elif kind in _BUCKETS:
            getattr(rec, _BUCKETS[kind]).append(obj)
        else:
            rec.other.append(obj)
    if not rec.meta:
        raise LogFormatError(f"{path}: line 1 is not the record's meta line (not a mission record?)")
    return rec
