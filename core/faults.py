"""Fault injection for fake devices: a seeded schedule of silence, garbage, disconnect and freeze.

A fake device declares ``faults: Faults = Field(default_factory=list, description=...)`` in its
``Config`` and builds a :class:`FaultSchedule` from it on configure. A profile then injects faults
per device::

    devices:
      lidar:
        params:
          faults: [{kind: silence, at_s: 30, for_s: 5}, {kind: garbage, at_s: 50, for_s: 2, rate: 0.3}]

``at_s`` is the time on the device's own stream clock (simulated time for the simulator's fakes,
which starts at 0 with the run; seconds since the fake started streaming for the byte-exact fakes)
and a fault is active for ``at_s <= t < at_s + for_s``. Faults of one device must not overlap.

The kinds, as every fake applies them:

- ``silence``: the device sends nothing during the interval; it stays connected and resumes at the
  end with fresh data.
- ``freeze``: the device keeps sending, on its usual schedule, the last message it sent before the
  fault, with that message's old stamp (a hung driver buffer, a stuck firmware).
- ``garbage``: the device keeps sending on time, but a fraction ``rate`` of what it sends is
  corrupted: bytes replaced by random bytes at the byte-exact fakes, values replaced by NaN,
  infinities or out-of-range numbers at the simulator's fakes (the stamp stays right).
- ``disconnect``: the device goes away: no data and, for an actuator, commands do not reach it.
  No :class:`~trenchbot.core.errors.DeviceError` is raised; the fake reports ``connected = False``
  during the interval, and the first data after it counts one reconnect (``reconnects`` in the
  fake's report).

Everything random (which bytes or values, what they become) comes from the schedule's own
generator: give it ``context.rng(f"{instance_id}:faults")`` (or ``seed=``) and the same run seed
gives the same corruption, without disturbing the device's own noise stream.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError
from trenchbot.core.errors import ConfigError

FaultKind = Literal["silence", "garbage", "disconnect", "freeze"]
FAULT_KINDS: tuple[FaultKind, ...] = ("silence", "garbage", "disconnect", "freeze")

#: Default fraction of bytes (byte-exact fakes) or values (simulator fakes) a ``garbage`` fault corrupts.
DEFAULT_GARBAGE_RATE = 0.1

T = TypeVar("T")

#: The measurement fields a ``garbage`` fault corrupts, per message type (the rest keeps the message's layout).
GARBAGE_FIELDS: dict[str, tuple[str, ...]] = {
    "LaserScan": ("ranges", "intensities"),
    "DepthImage": ("depth",),
    "Image": ("data",),
    "ImuSample": ("angular_velocity", "linear_acceleration"),
    "WheelOdometry": ("pose", "linear", "angular"),
    "GasReading": ("value",),
    "TemperatureReading": ("celsius",),
    "HumidityReading": ("relative_percent",),
    "WaterLevelReading": ("depth_m",),
}


class FaultSpec(BaseModel):
    """One fault: what happens (``kind``), from when (``at_s``) and for how long (``for_s``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: FaultKind = Field(description="silence | garbage | disconnect | freeze")
    at_s: float = Field(ge=0, allow_inf_nan=False, description="start, on the device's stream clock (s)")
    for_s: float = Field(gt=0, allow_inf_nan=False, description="duration (s)")
    rate: float = Field(
        DEFAULT_GARBAGE_RATE, gt=0, le=1,
        description="garbage only: fraction of bytes (byte-exact fakes) or values (simulator fakes) corrupted",
    )

    @property
    def end_s(self) -> float:
        return self.at_s + self.for_s

    def covers(self, t: float) -> bool:
        """True while the fault is active at time ``t``: ``at_s <= t < at_s + for_s``."""
        return self.at_s <= t < self.end_s


def _check_no_overlap(specs: list[FaultSpec]) -> list[FaultSpec]:
    ordered = sorted(enumerate(specs), key=lambda item: item[1].at_s)
    for (i, a), (j, b) in itertools.pairwise(ordered):
        if b.at_s < a.end_s:
            raise ValueError(
                f"faults {i} ({a.kind}, {a.at_s:g}-{a.end_s:g} s) and {j} ({b.kind}, {b.at_s:g}-{b.end_s:g} s) "
                "overlap; one device has one fault at a time"
            )
    return specs


#: The field type a device ``Config`` declares: ``faults: Faults = Field(default_factory=list, ...)``.
Faults = Annotated[list[FaultSpec], AfterValidator(_check_no_overlap)]

FAULTS_DESCRIPTION = (
    "fault injection: a list of {kind: silence|garbage|disconnect|freeze, at_s, for_s[, rate]} "
    "(docs/simulator.md, Fault injection)"
)

_FAULTS_ADAPTER: TypeAdapter[list[FaultSpec]] = TypeAdapter(Faults)


def parse_faults(raw: Iterable[FaultSpec | Mapping[str, Any]] | None, *, where: str = "faults") -> list[FaultSpec]:
    """Validate a list of fault specs; a :class:`ConfigError` names the key (``faults.1.at_s``)."""
    items = [spec.model_dump() if isinstance(spec, FaultSpec) else spec for spec in (raw or [])]
    try:
        return _FAULTS_ADAPTER.validate_python(items)
    except ValidationError as exc:
        parts = []
        for err in exc.errors():
            path = ".".join(str(p) for p in (where, *err["loc"]))
            msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"].removeprefix("Value error, ")
            got = err.get("input")
            got_text = "" if err["type"] == "missing" or isinstance(got, dict | list) else f" (got {got!r})"
            parts.append(f"{path}: {msg}{got_text}")
        raise ConfigError("; ".join(parts), key_path=None) from None


class FaultSchedule:
    """The faults of one device, in time order, with the seeded generator that corrupts its data.

    ``active(t)`` says which fault (if any) applies at ``t``. The helpers do the rest for a fake:
    :meth:`corrupt_bytes` / :meth:`corrupt_values` / :meth:`corrupt_message` for ``garbage``, and
    :class:`MessageFaults` the whole per-message logic (drop, freeze, corrupt, count reconnects)
    for a fake that produces messages.
    """

    def __init__(
        self,
        specs: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
        *,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        where: str = "faults",
    ) -> None:
        self.specs: tuple[FaultSpec, ...] = tuple(sorted(parse_faults(specs, where=where), key=lambda s: s.at_s))
        self.rng = rng if rng is not None else np.random.default_rng(seed if seed is not None else 0)

    def __bool__(self) -> bool:
        return bool(self.specs)

    def __len__(self) -> int:
        return len(self.specs)

    def active(self, t: float) -> FaultSpec | None:
        """The fault active at ``t``, or None."""
        for spec in self.specs:
            if spec.covers(t):
                return spec
            if spec.at_s > t:
                break
        return None

    def kind_at(self, t: float) -> FaultKind | None:
        spec = self.active(t)
        return spec.kind if spec is not None else None

    # ------------------------------------------------------------------ corruption helpers

    def corrupt_bytes(self, data: bytes, rate: float = DEFAULT_GARBAGE_RATE) -> bytes:
        """``data`` with each byte, with probability ``rate``, replaced by a different random byte."""
        if not data:
            return data
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        hit = self.rng.random(buf.size) < rate
        n = int(hit.sum())
        if n:
            # adding 1..255 modulo 256 always changes the byte
            buf[hit] = (buf[hit].astype(np.int64) + self.rng.integers(1, 256, n)) % 256
        return buf.tobytes()

    def garbage_value(self) -> float:
        """One bad reading: NaN, +/- infinity or a huge number of random sign."""
        choice = int(self.rng.integers(0, 4))
        if choice == 0:
            return math.nan
        if choice == 1:
            return math.inf
        if choice == 2:
            return -math.inf
        return float(self.rng.choice([-1.0, 1.0]) * 10.0 ** self.rng.uniform(4, 9))

    def corrupt_values(self, values: np.ndarray[Any, Any], rate: float = DEFAULT_GARBAGE_RATE) -> np.ndarray[Any, Any]:
        """A copy of a numeric array with a fraction ``rate`` of its entries replaced by bad readings.

        Float arrays get NaN / +-inf / huge values; integer arrays random values over their dtype's range.
        """
        out = np.array(values, copy=True)
        if out.size == 0:
            return out
        flat = out.reshape(-1)
        hit = np.flatnonzero(self.rng.random(flat.size) < rate)
        if hit.size == 0:
            return out
        if np.issubdtype(out.dtype, np.floating):
            kinds = self.rng.integers(0, 4, hit.size)
            bad = np.where(kinds == 0, np.nan, np.where(kinds == 1, np.inf, np.where(kinds == 2, -np.inf, 0.0)))
            huge = self.rng.choice([-1.0, 1.0], hit.size) * 10.0 ** self.rng.uniform(4, 9, hit.size)
            flat[hit] = np.where(kinds == 3, huge, bad).astype(out.dtype)
        elif np.issubdtype(out.dtype, np.integer):
            info = np.iinfo(out.dtype)
            flat[hit] = self.rng.integers(int(info.min), int(info.max), hit.size, endpoint=True, dtype=out.dtype)
        elif out.dtype == np.bool_:
            flat[hit] = ~flat[hit]
        return out

    def corrupt_message(self, message: T, rate: float = DEFAULT_GARBAGE_RATE,
                        fields: Sequence[str] | None = None) -> T:
        """A copy of a message dataclass with a fraction ``rate`` of its numeric values made bad.

        The candidates are the fields named in ``fields`` (default: :data:`GARBAGE_FIELDS` for the message's
        type, else every field): each float, float in a tuple, numpy array and nested dataclass (a pose)
        among them. The ``header`` (stamp, frame), strings, enums, integers outside arrays and the message's
        layout (array shapes, field types) stay as they are, so the message still parses: the measurement is
        garbage, not the format.
        """
        if fields is None:
            fields = GARBAGE_FIELDS.get(type(message).__name__)
        if fields is None or not dataclasses.is_dataclass(message) or isinstance(message, type):
            corrupted: T = self._corrupt(message, rate, top=True)
            return corrupted
        changes = {name: self._corrupt(getattr(message, name), rate) for name in fields}
        out: T = dataclasses.replace(message, **changes)
        return out

    def _corrupt(self, value: Any, rate: float, *, top: bool = False) -> Any:
        if isinstance(value, bool):
            return value
        if isinstance(value, float):
            return self.garbage_value() if self.rng.random() < rate else value
        if isinstance(value, np.ndarray):
            return self.corrupt_values(value, rate) if value.dtype != object else value
        if isinstance(value, tuple) and value and all(isinstance(v, float | int) and not isinstance(v, bool)
                                                      for v in value):
            return tuple(self._corrupt(float(v), rate) if isinstance(v, float) else v for v in value)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            changes: dict[str, Any] = {}
            for f in dataclasses.fields(value):
                if top and f.name == "header":
                    continue
                if f.name in ("intrinsics", "encoding", "frame_id", "child_frame_id"):
                    continue
                old = getattr(value, f.name)
                new = self._corrupt(old, rate)
                if new is not old:
                    changes[f.name] = new
            return dataclasses.replace(value, **changes) if changes else value
        return value


@dataclasses.dataclass(slots=True)
class FaultCounts:
    """What a device's faults did, for its report (``faults`` in summary.json)."""

    dropped: int = 0  # messages not sent (silence, disconnect)
    frozen: int = 0  # old messages sent again (freeze)
    corrupted: int = 0  # messages sent with garbage
    reconnects: int = 0  # disconnect intervals left with data flowing again
    episodes: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "dropped": self.dropped,
            "frozen": self.frozen,
            "corrupted": self.corrupted,
            "reconnects": self.reconnects,
            "episodes": list(self.episodes[:20]),
        }


class MessageFaults:
    """The per-message fault logic of a fake that produces groups of messages on a schedule.

    Each due time the fake renders its group of messages (the sensor still measures, so noise streams and
    integrated quantities such as wheel odometry stay as they would be without the fault) and passes it
    through :meth:`apply`, which returns what the device actually sends:

    - no fault: the group, remembered as the last sent;
    - ``silence`` / ``disconnect``: nothing (counted as dropped);
    - ``freeze``: the last group sent before the fault, unchanged (old stamps), once per due time;
      nothing when nothing was sent before;
    - ``garbage``: the group with a fraction ``rate`` of its values corrupted (stamps intact).

    The first group sent after a ``disconnect`` counts one reconnect. :attr:`connected` is False
    while a ``disconnect`` is active.
    """

    def __init__(self, schedule: FaultSchedule) -> None:
        self.schedule = schedule
        self.counts = FaultCounts()
        self._last: list[Any] = []
        self._current: FaultSpec | None = None
        self._was_disconnected = False
        self.connected = True

    def __bool__(self) -> bool:
        return bool(self.schedule)

    def state_at(self, t: float) -> FaultSpec | None:
        """The fault active at ``t``; records entering and leaving an episode and the connection state."""
        spec = self.schedule.active(t)
        if spec is not self._current:
            if spec is not None:
                self.counts.episodes.append({"kind": spec.kind, "at_s": spec.at_s, "for_s": spec.for_s})
            self._current = spec
        self.connected = spec is None or spec.kind != "disconnect"
        if spec is not None and spec.kind == "disconnect":
            self._was_disconnected = True
        return spec

    def apply(self, t: float, group: Sequence[T]) -> list[T]:
        """What the device sends at due time ``t`` instead of ``group`` (see the class docstring)."""
        spec = self.state_at(t)
        if spec is None or spec.kind == "garbage":
            if spec is not None:
                out = [self.schedule.corrupt_message(m, spec.rate) for m in group]
                self.counts.corrupted += len(out)
            else:
                out = list(group)
            if out:
                if self._was_disconnected:
                    self.counts.reconnects += 1
                    self._was_disconnected = False
                if spec is None:
                    self._last = list(out)
            return out
        if spec.kind == "freeze":
            self.counts.frozen += len(self._last)
            return list(self._last)
        self.counts.dropped += len(group)
        return []

    def report(self) -> dict[str, Any]:
        return self.counts.as_dict()
