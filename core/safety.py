"""The stale-input guard: the robot stops while a control input is old or missing.

The runtime tells the guard the message stamp of every control input it routes (:meth:`InputGuard.seen`):

- ``scan``: a LIDAR scan from a device;
- ``fused_scan``: a fused scan from a perception stage;
- ``pose``: a SLAM pose estimate (stamped with the scan it was computed from);
- ``odometry``: wheel odometry (the chassis status);
- ``imu``: an IMU sample;
- ``depth``: a depth image.

Each control cycle, before the fusion policy runs, :meth:`InputGuard.check` finds the inputs whose age
(cycle time minus the latest stamp) is over their ``max_age_s``. Ages come from message stamps, never from
arrival times, so a frozen device that repeats its last message with the old stamp is stale like a silent
one. While a *required* input is stale the robot waits for sensors: the runtime does not step the fusion
policy and commands zero speed, and it resumes as soon as every required input is fresh again. A stale
input that is not required (by default the depth camera: the fusion stage then uses the LIDAR alone) is
recorded but does not stop the robot.

``max_age_s`` per input: ``mission.safety.max_age_s[input]`` when given, otherwise ``stale_periods`` (2.5)
times the input's period, measured as the median interval of its last stamps, and at least
``min_age_s`` (1.5 control periods: the loop cannot see an age finer than its own period). With the
bench's rates and a 10 Hz loop: scan, fused scan and pose 0.25 s (stale once the third scan in a row is
missing), odometry and IMU 0.15 s, depth 1.25 s at 2 Hz. An input only counts once it has arrived: a run
without an IMU does not wait for one, and until its period is known (two stamps) its limit is
``first_age_s``.

For evaluation, the runtime hands the guard the ground-truth poses that the simulator publishes for the
observers (:meth:`InputGuard.ground_truth`); the guard measures with them how far the robot went on stale
data (from the stamp of the last fresh message to the end of the wait) and when it came to rest. Nothing
in the control path uses them.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import statistics
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from trenchbot.core.messages import ImuSample, Message, WheelOdometry

if TYPE_CHECKING:
    from trenchbot.core.profile import RobotSpec

log = logging.getLogger("trenchbot.safety")

InputName = Literal["pose", "scan", "fused_scan", "odometry", "imu", "depth"]
INPUT_NAMES: tuple[InputName, ...] = ("pose", "scan", "fused_scan", "odometry", "imu", "depth")
DEFAULT_REQUIRED: tuple[InputName, ...] = ("pose", "scan", "fused_scan", "odometry", "imu")

#: ground-truth speed (m/s) under which the robot counts as at rest
REST_SPEED = 0.005
#: the largest full-scale ranges of MEMS IMUs such as the MPU6050 (2000 deg/s, 16 g): a reading beyond is garbage
IMU_MAX_RATE = math.radians(2000.0) * 1.05
IMU_MAX_ACCEL = 16 * 9.80665 * 1.05


class SafetySpec(BaseModel):
    """``mission.safety``: the stale-input guard (docs/navigation.md, Stale inputs)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="stop the robot while a required control input is stale")
    required: list[InputName] = Field(
        default_factory=lambda: list(DEFAULT_REQUIRED),
        description="inputs whose staleness stops the robot (pose, scan, fused_scan, odometry, imu, depth)",
    )
    stale_periods: float = Field(2.5, gt=1, description="default max age, in periods of the input")
    min_age_s: float | None = Field(
        None, gt=0, description="lower bound of every default max age (s); null = 1.5 control periods"
    )
    first_age_s: float = Field(1.0, gt=0, description="max age of an input whose period is not known yet (s)")
    max_age_s: dict[InputName, float] = Field(
        default_factory=dict, description="max age per input (s), replacing the default from its rate"
    )


@dataclass
class _Input:
    name: str
    source: str = ""
    stamp: float = -math.inf
    messages: int = 0
    stamps: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=17))
    stale_since: float | None = None  # stamp of the last fresh message while stale
    episodes: list[dict[str, Any]] = field(default_factory=list)

    def period(self) -> float | None:
        gaps = [b - a for a, b in itertools.pairwise(self.stamps) if b > a]
        return statistics.median(gaps) if gaps else None


@dataclass
class _Stop:
    stale_from: float  # stamp of the last fresh message of the first stale required input
    detected: float
    inputs: list[str]
    ages: list[float]
    resumed: float | None = None
    travel: float | None = None
    at_rest: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "inputs": self.inputs,
            "ages_s": [round(a, 3) for a in self.ages],
            "last_fresh_s": round(self.stale_from, 3),
            "stopped_s": round(self.detected, 3),
            "at_rest_s": None if self.at_rest is None else round(self.at_rest, 3),
            "resumed_s": None if self.resumed is None else round(self.resumed, 3),
            "travel_on_stale_m": None if self.travel is None else round(self.travel, 4),
        }


class InputGuard:
    """Tracks the stamps of the control inputs and decides when the robot waits for sensors."""

    def __init__(self, spec: SafetySpec | None = None, *, control_rate_hz: float = 10.0) -> None:
        self.spec = spec or SafetySpec()
        self.min_age_s = self.spec.min_age_s if self.spec.min_age_s is not None else 1.5 / control_rate_hz
        self.fixed_ages: dict[str, float] = {str(k): float(v) for k, v in self.spec.max_age_s.items()}
        self.required: frozenset[str] = frozenset(self.spec.required) if self.spec.enabled else frozenset()
        self.inputs: dict[str, _Input] = {}
        self.stops: list[_Stop] = []
        self.waiting = False
        self.waiting_s = 0.0
        self._wait_start: float | None = None
        self.repeated_dropped = 0
        self.invalid_dropped = 0  # device IMU / odometry messages no real sensor could produce
        self._last_odometry: dict[str, WheelOdometry] = {}
        self._gt: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=1000)
        self._gt_seen = False
        self.fuses_depth = False  # a perception stage fuses depth into the scan (it falls back to the LIDAR)

    # ------------------------------------------------------------------ inputs

    def max_age(self, name: str) -> float:
        """The age over which input ``name`` is stale (s)."""
        fixed = self.fixed_ages.get(name)
        if fixed is not None:
            return float(fixed)
        entry = self.inputs.get(name)
        period = entry.period() if entry is not None else None
        if period is None:
            return self.spec.first_age_s
        return max(self.spec.stale_periods * period, self.min_age_s)

    def is_new(self, name: str, source: str, stamp: float) -> bool:
        """False for a message of input ``name`` from ``source`` not newer than the last one from there."""
        entry = self.inputs.get(name)
        if entry is None or entry.source != source:
            return True
        return stamp > entry.stamp

    def seen(self, name: str, source: str, stamp: float) -> None:
        """A message of input ``name`` from ``source`` stamped ``stamp``; an older or repeated stamp changes nothing."""
        entry = self.inputs.setdefault(name, _Input(name))
        if stamp <= entry.stamp:
            return
        entry.source = source
        entry.stamp = stamp
        entry.messages += 1
        entry.stamps.append(stamp)

    def implausible(self, source: str, message: Message, robot: RobotSpec) -> str | None:
        """Why a device's IMU sample or odometry cannot be a real reading, or None (other messages: None).

        IMU: a non-finite value, a rate beyond 2000 deg/s or a specific force beyond 16 g (5 % margin).
        Odometry: a non-finite value, a speed beyond twice the robot's limits, or a pose that moved from the
        last accepted one from ``source`` faster than twice ``max_linear_speed`` (plus 5 cm).
        """
        if isinstance(message, ImuSample):
            g, a = message.angular_velocity, message.linear_acceleration
            if not all(math.isfinite(v) for v in (*g, *a)):
                return "has non-finite values"
            if max(abs(v) for v in g) > IMU_MAX_RATE or math.sqrt(sum(v * v for v in a)) > IMU_MAX_ACCEL:
                return "is beyond an IMU's full scale"
            return None
        if isinstance(message, WheelOdometry):
            p = message.pose
            if not all(math.isfinite(v) for v in (p.x, p.y, p.yaw, message.linear, message.angular)):
                return "has non-finite values"
            if abs(message.linear) > 2 * robot.max_linear_speed or abs(message.angular) > 2 * robot.max_angular_speed:
                return "has a speed beyond twice the robot's limits"
            last = self._last_odometry.get(source)
            if last is not None:
                dt = max(message.header.stamp - last.header.stamp, 0.0)
                if math.hypot(p.x - last.pose.x, p.y - last.pose.y) > 2 * robot.max_linear_speed * dt + 0.05:
                    return "jumps further than the robot can drive"
            self._last_odometry[source] = message
        return None

    def stamps(self) -> dict[str, float]:
        return {name: entry.stamp for name, entry in self.inputs.items()}

    def ground_truth(self, stamp: float, x: float, y: float) -> None:
        """A ground-truth position (evaluation only): measures travel on stale data and the time of rest."""
        if self._gt and stamp <= self._gt[-1][0]:
            return
        prev = self._gt[-1] if self._gt else None
        self._gt.append((stamp, x, y))
        self._gt_seen = True
        if prev is None or not self.stops:
            return
        stop = self.stops[-1]
        step = math.hypot(x - prev[1], y - prev[2])
        if stop.resumed is None and stop.travel is not None and stamp > stop.stale_from:
            stop.travel += step
        if (stop.at_rest is None and stop.resumed is None and stamp > stop.detected
                and step / max(stamp - prev[0], 1e-9) < REST_SPEED):
            stop.at_rest = stamp

    def _travel_since(self, t0: float) -> float | None:
        if not self._gt_seen:
            return None
        pts = [p for p in self._gt if p[0] >= t0]
        before = [p for p in self._gt if p[0] < t0]
        travel = sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in itertools.pairwise(pts))
        if before and pts:  # the part of the straddling segment after t0
            a, b = before[-1], pts[0]
            travel += math.hypot(b[1] - a[1], b[2] - a[2]) * (b[0] - t0) / (b[0] - a[0])
        return travel

    # ------------------------------------------------------------------ the check

    def stale(self, t: float) -> list[tuple[str, float]]:
        """(input, age) of every tracked input older than its max age at ``t``."""
        out = []
        for name, entry in self.inputs.items():
            age = t - entry.stamp
            if age > self.max_age(name) + 1e-9:
                out.append((name, age))
        return out

    def check(self, t: float) -> bool:
        """Update the state at control time ``t``; True while the robot must wait for sensors."""
        stale = dict(self.stale(t))
        for name, entry in self.inputs.items():
            if name in stale and entry.stale_since is None:
                entry.stale_since = entry.stamp
                entry.episodes.append({"last_fresh_s": round(entry.stamp, 3), "detected_s": round(t, 3),
                                       "max_age_s": round(self.max_age(name), 3), "fresh_s": None})
                if name not in self.spec.required:
                    log.warning("%s is %.2f s old (max %.2f s) at t = %.2f s: not required, the robot goes on%s",
                                self.label(name), stale[name], self.max_age(name), t,
                                " (scan fusion uses the LIDAR alone)" if name == "depth" and self.fuses_depth else "")
            elif name not in stale and entry.stale_since is not None:
                entry.stale_since = None
                if entry.episodes:
                    entry.episodes[-1]["fresh_s"] = round(t, 3)
                if name not in self.spec.required:
                    log.info("%s fresh again at t = %.2f s", self.label(name), t)
        required = {name: age for name, age in stale.items() if name in self.required}
        if required and not self.waiting:
            self.waiting = True
            self._wait_start = t
            names = sorted(required, key=lambda n: -required[n])
            stale_from = min(self.inputs[n].stamp for n in names)
            stop = _Stop(stale_from, t, [self.label(n) for n in names], [required[n] for n in names])
            stop.travel = self._travel_since(stale_from)
            self.stops.append(stop)
            log.warning("waiting for sensors at t = %.2f s: %s; commanding zero speed", t, self.describe(required))
        elif not required and self.waiting:
            self.waiting = False
            assert self._wait_start is not None
            self.waiting_s += t - self._wait_start
            stop = self.stops[-1]
            stop.resumed = t
            log.warning("sensors fresh again at t = %.2f s after %.2f s waiting (%s): resuming",
                        t, t - self._wait_start, ", ".join(stop.inputs))
            self._wait_start = None
        return self.waiting

    def label(self, name: str) -> str:
        entry = self.inputs.get(name)
        return f"{name} ({entry.source})" if entry is not None and entry.source else name

    def describe(self, ages: dict[str, float]) -> str:
        return ", ".join(f"{self.label(n)} {a:.2f} s old (max {self.max_age(n):.2f} s)"
                         for n, a in sorted(ages.items(), key=lambda item: -item[1]))

    # ------------------------------------------------------------------ report

    def report(self, t_end: float) -> dict[str, Any]:
        """summary.json ``safety``."""
        waiting_s = self.waiting_s + (t_end - self._wait_start if self._wait_start is not None else 0.0)
        travels = [s.travel for s in self.stops if s.travel is not None]
        inputs: dict[str, Any] = {}
        for name, entry in self.inputs.items():
            period = entry.period()
            inputs[name] = {
                "source": entry.source,
                "required": name in self.spec.required,
                "messages": entry.messages,
                "period_s": None if period is None else round(period, 4),
                "max_age_s": round(self.max_age(name), 3),
                "stale_episodes": len(entry.episodes),
                "episodes": entry.episodes[:20],
            }
        notes = []
        depth = self.inputs.get("depth")
        if depth is not None and depth.episodes and "depth" not in self.spec.required:
            spans = ", ".join(f"{e['last_fresh_s']:g}-{e['fresh_s'] if e['fresh_s'] is not None else 'end'} s"
                              for e in depth.episodes[:5])
            fallback = "scan fusion used the LIDAR alone" if self.fuses_depth else "no stage fuses it"
            notes.append(f"depth camera stale ({spans}): {fallback}, the robot went on")
        return {
            "enabled": self.spec.enabled,
            "required": list(self.spec.required),
            "stale_input_stops": len(self.stops),
            "waiting_for_sensors_s": round(waiting_s, 3),
            "waiting_at_end": self.waiting,
            "max_travel_on_stale_m": round(max(travels), 4) if travels else (0.0 if self._gt_seen else None),
            "repeated_stamps_dropped": self.repeated_dropped,
            "invalid_dropped": self.invalid_dropped,
            "stops": [s.as_dict() for s in self.stops[:20]],
            "inputs": inputs,
            "notes": notes,
        }
