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
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from trenchbot.core import jsonout
from trenchbot.core.errors import LogFormatError
from trenchbot.core.fileio import atomic_open
from trenchbot.core.messages import OccupancyGrid

RECORD_DIR = "inspection"
RECORD_FILE = "record.jsonl"
MAP_FILE = "map.npz"
FRAMES_DIR = "frames"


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
        line = jsonout.dumps({"type": line_type, "t": t, **fields}, separators=(",", ":"))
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
        with atomic_open(self.frames_dir / name, "wb") as fh:
            matplotlib.image.imsave(fh, rgb, format="png")
        self.write("frame", t, kind=kind, file=f"{FRAMES_DIR}/{name}", label=label, **fields)
        return name

    def save_map(self, grid: OccupancyGrid) -> None:
        """Replace ``map.npz`` atomically with the grid."""
        with atomic_open(self.folder / MAP_FILE, "wb") as fh:
            np.savez_compressed(
                fh,
                data=grid.data,
                resolution=np.float64(grid.resolution),
                origin=np.array([grid.origin.x, grid.origin.y, grid.origin.yaw]),
            )

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                self._file = None


#: lines of a record file longer than this are not parsed (a damaged file with no newline for megabytes)
MAX_LINE_BYTES = 1 << 20
#: a frame image larger than this is not embedded in the report
MAX_FRAME_BYTES = 16 << 20
#: at most this many problems are listed one by one; the rest are counted
MAX_LISTED_PROBLEMS = 20
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: a grading that would cut the record into more segments than this is refused (damaged segment_m)
MAX_SEGMENTS = 100_000

#: |x|, |y| and |chainage| above this (m) are damage, not a trench (and would make the report's
#: per-segment grading and route drawing loop over billions of steps)
MAX_COORDINATE_M = 1e6

# field -> (expected kind, required); kinds: "num" finite number, "num?" finite number or null,
# "pos", "pos?" a finite number within MAX_COORDINATE_M (or null), "str", "str?" string or null,
# "list?", "dict?"
_COMMON: dict[str, tuple[str, bool]] = {"t": ("num", True)}
_SCHEMAS: dict[str, dict[str, tuple[str, bool]]] = {
    # the meta line's route, rules and grading are checked when they are used (MissionRecord.route(),
    # .rules(), .grading()): one bad entry costs that entry, not the line
    "meta": {"profile": ("str?", False), "route_start_chainage": ("pos?", False)},
    "reading": {"quantity": ("str", True), "value": ("num?", False), "unit": ("str?", False),
                "x": ("pos?", False), "y": ("pos?", False), "chainage_m": ("pos?", False), "state": ("str?", False)},
    "alarm": {"rule": ("str", True), "quantity": ("str", True), "change": ("str", True), "level": ("str?", True),
              "action": ("str", True), "value": ("num?", True), "threshold": ("num?", False),
              "time_s": ("num", True), "chainage_m": ("pos?", False), "x": ("pos?", False), "y": ("pos?", False),
              "unit": ("str?", False)},
    "state": {"from": ("str?", False), "to": ("str", True), "reason": ("str?", False), "chainage_m": ("pos?", False)},
    "checkpoint": {"name": ("str?", False), "event": ("str?", False), "chainage_m": ("pos?", False),
                   "actions": ("list?", False)},
    "frame": {"kind": ("str", True), "file": ("str", True), "label": ("str?", False), "max_c": ("num?", False),
              "chainage_m": ("pos?", False), "x": ("pos?", False), "y": ("pos?", False)},
    "pose": {"x": ("pos", True), "y": ("pos", True), "yaw": ("num?", False), "chainage_m": ("pos?", False),
             "state": ("str?", False)},
    "end": {"summary": ("dict?", False)},
}


def _kind_ok(value: Any, kind: str) -> bool:
    if value is None:
        return kind.endswith("?")
    base = kind.rstrip("?")
    if base in ("num", "pos"):
        if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
            return False
        return base == "num" or abs(value) <= MAX_COORDINATE_M
    if base == "str":
        return isinstance(value, str)
    if base == "list":
        return isinstance(value, list)
    return isinstance(value, dict)


def check_line(obj: Any) -> str | None:
    """Why a parsed record line is unusable (missing or mistyped field, unsafe frame path), or None."""
    if not isinstance(obj, dict):
        return f"a JSON {type(obj).__name__}, not an object"
    kind = obj.get("type")
    if not isinstance(kind, str):
        return "no 'type' string"
    for name, (expected, required) in {**_COMMON, **_SCHEMAS.get(kind, {})}.items():
        if name not in obj:
            if required:
                return f"{kind} line without {name!r}"
            continue
        if not _kind_ok(obj[name], expected):
            what = {"num": "a finite number", "pos": f"a number within +-{MAX_COORDINATE_M:g} m", "str": "a string",
                    "list": "a list", "dict": "an object"}[
                expected.rstrip("?")]
            return f"{kind} line: {name!r} is {_short(obj[name])}, not {what}"
    if kind == "alarm" and (obj.get("x") is None) != (obj.get("y") is None):
        return "alarm line with only one of 'x' and 'y'"
    if kind == "frame":
        parts = Path(obj["file"]).parts
        if not parts or Path(obj["file"]).is_absolute() or ".." in parts:
            return f"frame line: file {_short(obj['file'], 200)} is not a path inside the record folder"
    return None


def _short(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass
class MissionRecord:
    """A record read back: lines by type, whether the run ended cleanly, and what could not be read.

    ``bad_lines`` lists the skipped line numbers (1-based), ``line_problems`` why each was skipped;
    ``warnings`` holds the problems with the files beside the record (map, frames, summary, meta).
    """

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
    line_problems: dict[int, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    other: list[dict[str, Any]] = field(default_factory=list)
    lines_read: int = 0
    path: Path | None = None

    @property
    def complete(self) -> bool:
        return self.end is not None

    @property
    def damaged(self) -> bool:
        """True when a line was skipped or a file beside the record could not be used."""
        return bool(self.bad_lines or self.warnings)

    @property
    def last_time(self) -> float:
        times = [x["t"] for lst in (self.readings, self.poses, self.states, self.alarms) for x in lst[-1:]]
        return max(times, default=0.0)

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)

    def problems(self) -> list[str]:
        """One line per problem: the skipped lines (the first ``MAX_LISTED_PROBLEMS`` by number, then a
        count), the torn last line, then the file warnings."""
        name = self.path.name if self.path is not None else RECORD_FILE
        out: list[str] = []
        if self.bad_lines:
            total = self.lines_read + len(self.bad_lines)
            out.append(f"{name}: skipped {len(self.bad_lines)} of {total} lines")
            for number in self.bad_lines[:MAX_LISTED_PROBLEMS]:
                out.append(f"{name} line {number}: {self.line_problems.get(number, 'unreadable')}")
            if len(self.bad_lines) > MAX_LISTED_PROBLEMS:
                out.append(f"{name}: {len(self.bad_lines) - MAX_LISTED_PROBLEMS} more unreadable lines")
        if self.torn_last_line:
            out.append(f"{name}: the last line is torn (the run was stopped while writing it) and was dropped")
        return out + self.warnings

    def rules(self) -> dict[str, Any]:
        """The alarm rules of the meta line (name -> AlarmRule); a rule that does not validate is left out
        with a warning; without a readable meta line, the default rules."""
        from pydantic import ValidationError
        from trenchbot.core.plugin import format_validation_error
        from trenchbot.plugins.inspection.alarms import AlarmRule, default_rules

        if not self.meta:
            return default_rules()
        raw = self.meta.get("rules") or {}
        if not isinstance(raw, dict):
            self.warn(f"meta line: rules is {_short(raw)}, not an object; no thresholds are used")
            return {}
        out: dict[str, Any] = {}
        for name, spec in raw.items():
            try:
                out[str(name)] = AlarmRule.model_validate(spec)
            except ValidationError as exc:
                self.warn(f"meta line: alarm rule {name!r} is invalid and left out "
                          f"({format_validation_error(exc, f'rules.{name}')[:300]})")
        return out

    def grading(self) -> Any:
        """The meta line's GradingConfig; the defaults (with a warning) when it does not validate."""
        from pydantic import ValidationError
        from trenchbot.core.plugin import format_validation_error
        from trenchbot.plugins.inspection.assessment import GradingConfig

        spec = self.meta.get("grading") or {}
        try:
            config = GradingConfig.model_validate(spec)
        except ValidationError as exc:
            self.warn(f"meta line: grading is invalid, the defaults are used "
                      f"({format_validation_error(exc, 'grading')[:300]})")
            return GradingConfig()
        furthest = max((abs(r["chainage_m"]) for r in self.readings if r.get("chainage_m") is not None), default=0.0)
        if furthest / config.segment_m > MAX_SEGMENTS:
            self.warn(f"meta line: grading segment_m {config.segment_m:g} would make over {MAX_SEGMENTS} segments; "
                      "the defaults are used")
            return GradingConfig()
        return config

    def route(self) -> np.ndarray:
        """The meta line's route as an (N, 2) array; empty (with a warning) when it is not a list of points."""
        raw = self.meta.get("route")
        if raw is None:
            return np.zeros((0, 2))
        try:
            arr = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.zeros(0)
        if (arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 2 or not np.isfinite(arr).all()
                or np.abs(arr).max() > MAX_COORDINATE_M):
            self.warn(f"meta line: route {_short(raw)} is not a list of [x, y] points within "
                      f"+-{MAX_COORDINATE_M:g} m; not drawn")
            return np.zeros((0, 2))
        if np.any(np.linalg.norm(np.diff(arr, axis=0), axis=1) < 1e-9):
            self.warn("meta line: route has two equal consecutive points; not drawn")
            return np.zeros((0, 2))
        return arr

    def frame_path(self, frame: Mapping[str, Any]) -> Path | None:
        """The PNG file of a ``frame`` line when it is a readable PNG inside the record folder, else None
        (with a warning naming the file)."""
        rel = str(frame.get("file") or "")
        path = self.folder / rel
        try:
            inside = path.resolve().is_relative_to(self.folder.resolve())
            if not inside:
                self.warn(f"frame {rel}: outside the record folder; not shown")
                return None
            if not path.is_file():
                self.warn(f"frame {rel}: missing; not shown")
                return None
            size = path.stat().st_size
            if size > MAX_FRAME_BYTES:
                self.warn(f"frame {rel}: {size} bytes, over {MAX_FRAME_BYTES}; not shown")
                return None
            with open(path, "rb") as fh:
                head = fh.read(len(PNG_MAGIC))
                fh.seek(max(0, size - 12))
                tail = fh.read(12)
        except OSError as exc:
            self.warn(f"frame {rel}: unreadable ({exc.strerror or exc}); not shown")
            return None
        if head != PNG_MAGIC or b"IEND" not in tail:
            self.warn(f"frame {rel}: not a whole PNG file (damaged or cut short); not shown")
            return None
        return path

    def map(self) -> OccupancyGrid | None:
        """The map snapshot, or None: absent, or damaged (then with a warning naming ``map.npz``)."""
        path = self.folder / MAP_FILE
        if not path.is_file():
            return None
        try:
            return _load_map(path)
        except LogFormatError as exc:
            self.warn(f"{MAP_FILE}: {exc}; the map is not drawn")
            return None

    def run_summary(self, folder: Path) -> dict[str, Any]:
        """``summary.json`` (or ``run.json``) of the run's folder; else the end line's summary. A file that
        is not a JSON object is skipped with a warning naming it."""
        for name in ("summary.json", "run.json"):
            p = folder / name
            if not p.is_file():
                continue
            try:
                data = json.loads(p.read_bytes())
            except (ValueError, RecursionError, OSError) as exc:
                self.warn(f"{name}: unreadable ({_json_problem(exc)}); not used")
                continue
            if isinstance(data, dict):
                return data
            self.warn(f"{name}: a JSON {type(data).__name__}, not an object; not used")
        end = (self.end or {}).get("summary")
        return dict(end) if isinstance(end, dict) else {}


def _json_problem(exc: BaseException) -> str:
    if isinstance(exc, json.JSONDecodeError):
        return f"not JSON at column {exc.colno}: {exc.msg}"
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text at byte {exc.start}"
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    return f"{type(exc).__name__}: {exc}"


def _load_map(path: Path) -> OccupancyGrid:
    """Read ``map.npz``, checking every array's declared size against the bytes it holds before loading
    it (a damaged shape must not allocate gigabytes); LogFormatError naming what is wrong."""
    from trenchbot.core.messages import Pose2D

    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for name in ("data.npy", "resolution.npy", "origin.npy"):
                try:
                    info = zf.getinfo(name)
                except KeyError:
                    raise LogFormatError(f"no array {name[:-4]!r}") from None
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                    elif version == (2, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                    else:
                        raise LogFormatError(f"array {name[:-4]!r}: unsupported .npy version {version}")
                    if dtype.hasobject:
                        raise LogFormatError(f"array {name[:-4]!r} holds Python objects")
                    need = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                    if need > info.file_size:
                        raise LogFormatError(f"array {name[:-4]!r} claims shape {shape} ({need} bytes) but holds "
                                             f"{info.file_size} bytes")
                    body = fh.read(need)
                    if len(body) != need:
                        raise LogFormatError(f"array {name[:-4]!r} is cut short")
                    arr = np.frombuffer(body, dtype=dtype).reshape(shape, order="F" if fortran else "C")
                    arrays[name[:-4]] = arr
    except LogFormatError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, zlib.error) as exc:
        raise LogFormatError(f"not a readable npz file ({type(exc).__name__}: {exc})") from None
    data, resolution, origin = arrays["data"], arrays["resolution"], arrays["origin"]
    if data.ndim != 2 or data.dtype.kind not in "iu":
        raise LogFormatError(f"data is {data.dtype} of shape {data.shape}, not a 2-D integer grid")
    if resolution.size != 1 or not np.isfinite(resolution).all() or float(resolution.ravel()[0]) <= 0:
        raise LogFormatError(f"resolution {resolution.ravel()[:3].tolist()} is not one positive number")
    if origin.shape != (3,) or not np.isfinite(origin).all():
        raise LogFormatError(f"origin {origin.ravel()[:4].tolist()} is not three finite numbers")
    o = origin.astype(np.float64)
    return OccupancyGrid(float(resolution.ravel()[0]), Pose2D(float(o[0]), float(o[1]), float(o[2])),
                         data.astype(np.int8, copy=True))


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
    for candidate in (folder / RECORD_DIR / RECORD_FILE, folder / RECORD_FILE):
        if candidate.exists():
            raise LogFormatError(f"{candidate}: not a regular file (a mission record is a JSON-lines file)")
    raise LogFormatError(
        f"{folder}: no mission record (expected {RECORD_DIR}/{RECORD_FILE}; was the inspection-monitor observer enabled?)"
    )


def parse_line(line: bytes) -> tuple[dict[str, Any] | None, str | None, str | None]:
    """(object, None, type) for a usable record line, else (None, why it is not, its type if it has one):
    never raises."""
    if len(line) > MAX_LINE_BYTES:
        return None, f"{len(line)} bytes long, over {MAX_LINE_BYTES} (damaged: no line break)", None
    try:
        obj = json.loads(line)
    except (ValueError, RecursionError) as exc:
        return None, _json_problem(exc), None
    kind = obj.get("type") if isinstance(obj, dict) and isinstance(obj.get("type"), str) else None
    problem = check_line(obj)
    return (obj, None, kind) if problem is None else (None, problem, kind)


def read_record(folder: str | Path) -> MissionRecord:
    """Read a (possibly partial or damaged) record. A torn last line is dropped and flagged; any other
    line that is not JSON, or lacks or mistypes a field its type needs, is skipped and listed in
    ``bad_lines`` / ``line_problems``. A record whose meta line is damaged is still read (with a
    warning; the default alarm rules stand in). LogFormatError (exit status 2) when nothing is usable:
    an empty file, no readable line, or a first readable line that is not a meta line (a foreign file)."""
    path = find_record(folder)
    rec = MissionRecord(folder=path.parent, path=path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not raw.strip():
        raise LogFormatError(f"{path}: the record is empty ({len(raw)} bytes): nothing to report")
    lines = raw.split(b"\n")
    ends_clean = raw.endswith(b"\n")
    first_good: int | None = None
    first_typed = True
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        obj, problem, kind = parse_line(line)
        if kind is not None and first_typed:
            first_typed = False
            if kind != "meta" and 1 not in rec.bad_lines and number == 1:
                raise LogFormatError(f"{path}: line 1 is a {kind!r} line, not the record's meta line "
                                     "(not a mission record?)")
        if obj is None:
            if number == len(lines) and not ends_clean and first_good is not None:
                rec.torn_last_line = True
            else:
                rec.bad_lines.append(number)
                rec.line_problems[number] = problem or "unreadable"
            continue
        rec.lines_read += 1
        kind = obj["type"]
        if first_good is None:
            first_good = number
        if kind == "meta":
            if rec.meta:
                rec.bad_lines.append(number)
                rec.line_problems[number] = "a second meta line"
                rec.lines_read -= 1
                continue
            rec.meta = obj
        elif kind == "end":
            rec.end = obj
        elif kind in _BUCKETS:
            getattr(rec, _BUCKETS[kind]).append(obj)
        else:
            rec.other.append(obj)
    if first_good is None:
        detail = rec.line_problems.get(rec.bad_lines[0], "unreadable") if rec.bad_lines else "torn"
        raise LogFormatError(f"{path}: no readable line in {len(raw)} bytes (line 1: {detail}): not a usable "
                             "mission record")
    if not rec.meta:
        rec.warn(f"{path.name} line 1: the meta line is unreadable ({rec.line_problems.get(1, 'damaged')}); "
                 "profile, route and grading are unknown, the default alarm thresholds are used")
    return rec
