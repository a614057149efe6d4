"""Alarm engine: per-quantity thresholds with hysteresis, levels and actions.

Pure Python, no plugin machinery: the inspection monitor feeds it readings, the mission reads the
actions of the alarms it raises.

A :class:`AlarmRule` watches one quantity in one direction (``above`` for CH4, ``below`` for O2)
with one or more :class:`AlarmThreshold` steps, each a level (notice < warning < danger), a set
value, a clear value (hysteresis: an ``above`` alarm stays up until the value falls *below* its
clear value) and an action for the mission. The defaults in :func:`default_rules` carry the
source of every number (``docs/inspection.md`` and ``../shared/docs/reference/inspection.md``),
tagged C (checked in a stored copy of the source), S (seen on a secondary page) or U (an
assumption, to be confirmed).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from trenchbot.core.errors import ConfigError
from trenchbot.core.plugin import format_validation_error


class Quantity(enum.StrEnum):
    """What the inspection payload measures (units in :data:`UNITS`)."""

    O2 = "o2"
    CH4 = "ch4"
    CO = "co"
    H2S = "h2s"
    TEMPERATURE = "temperature"
    IR_HOTSPOT = "ir_hotspot"
    IR_MAX = "ir_max"
    HUMIDITY = "humidity"
    WATER_DEPTH = "water_depth"


UNITS: dict[Quantity, str] = {
    Quantity.O2: "%vol",
    Quantity.CH4: "%LEL",
    Quantity.CO: "ppm",
    Quantity.H2S: "ppm",
    Quantity.TEMPERATURE: "degC",
    Quantity.IR_HOTSPOT: "K above ambient",
    Quantity.IR_MAX: "degC",
    Quantity.HUMIDITY: "%RH",
    Quantity.WATER_DEPTH: "m",
}


class Level(enum.StrEnum):
    NOTICE = "notice"
    WARNING = "warning"
    DANGER = "danger"

    @property
    def rank(self) -> int:
        return _LEVEL_RANK[self]


_LEVEL_RANK = {Level.NOTICE: 1, Level.WARNING: 2, Level.DANGER: 3}


class Action(enum.StrEnum):
    """What the mission does when an alarm is raised (in increasing priority)."""

    NOTE = "note"  # log it, tell the operator, carry on
    STOP_AND_HOLD = "stop-and-hold"  # stop and keep sampling until it clears or the hold times out
    RETURN_TO_START = "return-to-start"  # abandon the rest of the route, drive back
    DO_NOT_ENTER = "do-not-enter"  # flooded: back out, mark the section, do not go further

    @property
    def priority(self) -> int:
        return _ACTION_PRIORITY[self]


_ACTION_PRIORITY = {Action.NOTE: 0, Action.STOP_AND_HOLD: 1, Action.RETURN_TO_START: 2, Action.DO_NOT_ENTER: 3}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AlarmThreshold(_Strict):
    """One step of a rule: raise at ``value``, clear past ``clear`` (hysteresis)."""

    level: Level
    value: float
    clear: float | None = Field(None, description="clear value; default: value -/+ the rule's hysteresis")
    action: Action = Action.NOTE
    source: str = ""
    confidence: Literal["C", "S", "U"] = "U"


class AlarmRule(_Strict):
    """Thresholds for one quantity in one direction."""

    quantity: Quantity
    direction: Literal["above", "below"] = "above"
    thresholds: list[AlarmThreshold] = Field(default_factory=list)
    hysteresis: float = Field(0.0, ge=0, description="default gap between set and clear values (quantity units)")
    min_duration_s: float = Field(0.0, ge=0, description="the value must stay past the set value this long")
    enabled: bool = True

    @model_validator(mode="after")
    def _ordered(self) -> AlarmRule:
        sign = 1.0 if self.direction == "above" else -1.0
        for t in self.thresholds:
            if t.clear is None:
                t.clear = t.value - sign * self.hysteresis
            if sign * (t.value - t.clear) < 0:
                side = "at or below" if sign > 0 else "at or above"
                raise ValueError(f"{t.level.value}: clear value {t.clear} must be {side} the set value {t.value}")
        for a, b in zip(self.thresholds, self.thresholds[1:], strict=False):
            if b.level.rank <= a.level.rank:
                raise ValueError("thresholds must go up in level (notice, warning, danger)")
            if sign * (b.value - a.value) <= 0:
                order = "increasing" if sign > 0 else "decreasing"
                raise ValueError(f"set values must be {order} with the level for a rule {self.direction}")
        return self

    def unit(self) -> str:
        return UNITS[self.quantity]


def default_rules() -> dict[str, AlarmRule]:
    """The default alarm rules. Sources and confidence tags: docs/inspection.md."""
    T = AlarmThreshold
    A = Action
    L = Level
    rules = {
        "o2_low": AlarmRule(
            quantity=Quantity.O2,
            direction="below",
            thresholds=[
                T(level=L.WARNING, value=19.5, clear=19.7, action=A.NOTE, confidence="C",
                  source="29 CFR 1910.146(b) / 1910.134: oxygen-deficient below 19.5 %; detector low alarm"),
                T(level=L.DANGER, value=18.0, clear=18.3, action=A.STOP_AND_HOLD, confidence="S",
                  source="GB/T 51274 and GBZ/T 205-2007: O2 at least 18 %vol"),
            ],
        ),
        "o2_high": AlarmRule(
            quantity=Quantity.O2,
            direction="above",
            thresholds=[
                T(level=L.WARNING, value=23.5, clear=23.3, action=A.NOTE, confidence="S",
                  source="29 CFR 1910.146(b): oxygen-enriched above 23.5 %"),
            ],
        ),
        "ch4": AlarmRule(
            quantity=Quantity.CH4,
            thresholds=[
                T(level=L.WARNING, value=10.0, clear=8.0, action=A.STOP_AND_HOLD, confidence="C",
                  source="29 CFR 1910.146 hazardous above 10 % LFL; Industrial Scientific LEL low alarm 10 %"),
                T(level=L.DANGER, value=20.0, clear=15.0, action=A.RETURN_TO_START, confidence="S",
                  source="GB 50838-2015 alarm set point <= 20 % LEL; Industrial Scientific LEL high alarm 20 %"),
            ],
        ),
        "co": AlarmRule(
            quantity=Quantity.CO,
            thresholds=[
                T(level=L.WARNING, value=35.0, clear=30.0, action=A.NOTE, confidence="C",
                  source="NIOSH REL 35 ppm TWA; Industrial Scientific CO low alarm 35 ppm"),
                T(level=L.DANGER, value=70.0, clear=60.0, action=A.STOP_AND_HOLD, confidence="C",
                  source="Industrial Scientific CO high alarm 70 ppm (2 x OSHA-style low alarm)"),
            ],
        ),
        "h2s": AlarmRule(
            quantity=Quantity.H2S,
            thresholds=[
                T(level=L.WARNING, value=10.0, clear=8.0, action=A.NOTE, confidence="C",
                  source="NIOSH REL 10 ppm 10-min ceiling; Industrial Scientific H2S low alarm 10 ppm"),
                T(level=L.DANGER, value=20.0, clear=15.0, action=A.STOP_AND_HOLD, confidence="C",
                  source="OSHA ceiling 20 ppm; Industrial Scientific H2S high alarm 20 ppm"),
            ],
        ),
        "temperature": AlarmRule(
            quantity=Quantity.TEMPERATURE,
            thresholds=[
                T(level=L.WARNING, value=40.0, clear=38.0, action=A.NOTE, confidence="S",
                  source="GB/T 51274 utility-tunnel monitoring: temperature alarm 40 degC"),
                T(level=L.DANGER, value=50.0, clear=47.0, action=A.RETURN_TO_START, confidence="U",
                  source="assumption (possible fire); no standard found"),
            ],
        ),
        "ir_hotspot": AlarmRule(
            quantity=Quantity.IR_HOTSPOT,
            thresholds=[
                T(level=L.NOTICE, value=11.0, clear=9.0, action=A.NOTE, confidence="C",
                  source="NETA MTS delta-T vs ambient 11-20 degC: probable deficiency"),
                T(level=L.WARNING, value=21.0, clear=19.0, action=A.NOTE, confidence="C",
                  source="NETA MTS delta-T vs ambient 21-40 degC: monitor until repaired"),
                T(level=L.DANGER, value=40.0, clear=37.0, action=A.STOP_AND_HOLD, confidence="C",
                  source="NETA MTS delta-T vs ambient > 40 degC: major, repair now"),
            ],
        ),
        "humidity": AlarmRule(
            quantity=Quantity.HUMIDITY,
            thresholds=[
                T(level=L.NOTICE, value=90.0, clear=87.0, action=A.NOTE, confidence="U",
                  source="RH <= 90 % claimed for GB 50838 7.5 (unconfirmed)"),
                T(level=L.WARNING, value=95.0, clear=92.0, action=A.NOTE, confidence="C",
                  source="condensation zones measured at RH 95-100 % in a Shanghai cable tunnel"),
            ],
        ),
        "water_depth": AlarmRule(
            quantity=Quantity.WATER_DEPTH,
            thresholds=[
                T(level=L.WARNING, value=0.03, clear=0.02, action=A.NOTE, confidence="U",
                  source="assumption: standing water, half the wading limit"),
                T(level=L.DANGER, value=0.06, clear=0.04, action=A.DO_NOT_ENTER, confidence="U",
                  source="assumed wading limit 60 mm: below the lowest bracket (~100 mm) and the 120 mm body"),
            ],
        ),
    }
    return rules


def build_rules(overrides: Mapping[str, Any] | None = None, *, where: str = "alarms") -> dict[str, AlarmRule]:
    """The default rules with ``overrides`` merged in (a mapping rule name -> rule fields).

    A rule given with ``thresholds`` replaces the default thresholds; other fields merge. A new
    name adds a rule (it must name its ``quantity``). Bad input raises :class:`ConfigError`.
    """
    rules = default_rules()
    for name, patch in (overrides or {}).items():
        if not isinstance(patch, Mapping):
            raise ConfigError(f"must be a mapping of rule fields, got {type(patch).__name__}", key_path=f"{where}.{name}")
        base = rules[name].model_dump() if name in rules else {}
        merged = {**base, **dict(patch)}
        if "thresholds" in patch:
            # recompute default clear values from the hysteresis for the new thresholds
            merged["thresholds"] = [dict(t) for t in patch["thresholds"]]
        try:
            rules[name] = AlarmRule.model_validate(merged)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, prefix=f"{where}.{name}")) from None
    return {name: rule for name, rule in rules.items() if rule.enabled}


@dataclass(slots=True)
class AlarmEvent:
    """A change of an alarm's state: ``raised`` (new, or a higher level), ``lowered`` or ``cleared``."""

    rule: str
    quantity: str
    change: Literal["raised", "lowered", "cleared"]
    level: str | None
    action: str
    value: float
    threshold: float | None
    time_s: float
    chainage_m: float | None = None
    x: float | None = None
    y: float | None = None
    unit: str = ""
    source: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def message(self) -> str:
        where = f" at chainage {self.chainage_m:.1f} m" if self.chainage_m is not None else ""
        if self.change == "cleared":
            return f"{self.rule} cleared ({self.value:.3g} {self.unit}){where}"
        return (
            f"{self.rule} {self.change} to {self.level}: {self.value:.3g} {self.unit} "
            f"(threshold {self.threshold:g}){where}; action {self.action}"
        )


@dataclass(slots=True)
class _RuleState:
    level: int = -1  # index into thresholds, -1 = normal
    pending: int = -1
    pending_since: float = math.nan
    peak: float = math.nan


@dataclass
class AlarmEngine:
    """Evaluates readings against rules and reports state changes, with hysteresis and debounce."""

    rules: dict[str, AlarmRule] = field(default_factory=default_rules)

    def __post_init__(self) -> None:
        self._state = {name: _RuleState() for name in self.rules}
        self._by_quantity: dict[Quantity, list[str]] = {}
        for name, rule in self.rules.items():
            self._by_quantity.setdefault(rule.quantity, []).append(name)

    def rules_for(self, quantity: Quantity) -> list[tuple[str, AlarmRule]]:
        return [(n, self.rules[n]) for n in self._by_quantity.get(quantity, [])]

    def update(
        self,
        quantity: Quantity,
        value: float,
        time_s: float,
        *,
        chainage_m: float | None = None,
        x: float | None = None,
        y: float | None = None,
    ) -> list[AlarmEvent]:
        """Feed one reading; returns the alarm changes it causes (often none). NaN is ignored."""
        if not math.isfinite(value):
            return []
        events: list[AlarmEvent] = []
        for name in self._by_quantity.get(quantity, []):
            rule = self.rules[name]
            state = self._state[name]
            new = self._target_level(rule, state.level, value)
            if new > state.level:
                if rule.min_duration_s > 0:
                    if state.pending != new:
                        state.pending, state.pending_since = new, time_s
                    if time_s - state.pending_since < rule.min_duration_s - 1e-9:
                        continue
                state.pending = -1
            else:
                state.pending = -1
            if new == state.level:
                continue
            change: Literal["raised", "lowered", "cleared"]
            change = "raised" if new > state.level else ("cleared" if new < 0 else "lowered")
            threshold = rule.thresholds[new] if new >= 0 else rule.thresholds[state.level]
            events.append(
                AlarmEvent(
                    rule=name,
                    quantity=quantity.value,
                    change=change,
                    level=threshold.level.value if new >= 0 else None,
                    action=threshold.action.value if change == "raised" else Action.NOTE.value,
                    value=float(value),
                    threshold=threshold.value if change != "cleared" else threshold.clear,
                    time_s=float(time_s),
                    chainage_m=chainage_m,
                    x=x,
                    y=y,
                    unit=rule.unit(),
                    source=threshold.source,
                )
            )
            state.level = new
        return events

    @staticmethod
    def _target_level(rule: AlarmRule, current: int, value: float) -> int:
        sign = 1.0 if rule.direction == "above" else -1.0
        level = -1
        for i, t in enumerate(rule.thresholds):
            assert t.clear is not None
            past_set = sign * (value - t.value) >= 0
            holding = i <= current and sign * (value - t.clear) > 0
            if past_set or holding:
                level = i
        return level

    def active(self) -> dict[str, tuple[Level, Action]]:
        """Rules now in alarm: name -> (level, action of that level)."""
        out = {}
        for name, state in self._state.items():
            if state.level >= 0:
                t = self.rules[name].thresholds[state.level]
                out[name] = (t.level, t.action)
        return out

    def level_of(self, rule: str) -> Level | None:
        state = self._state[rule]
        return self.rules[rule].thresholds[state.level].level if state.level >= 0 else None

    def reset(self) -> None:
        self._state = {name: _RuleState() for name in self.rules}


def summary_alarms(events: Iterable[AlarmEvent | Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The ``alarms`` list of summary.json: every raise, with quantity, level, value, chainage, time, action."""
    out = []
    for e in events:
        d = e.as_dict() if isinstance(e, AlarmEvent) else dict(e)
        if d.get("change") != "raised":
            continue
        out.append(
            {
                "quantity": d["quantity"],
                "rule": d["rule"],
                "level": d["level"],
                "value": d["value"],
                "unit": d.get("unit", ""),
                "chainage_m": d.get("chainage_m"),
                "time_s": d["time_s"],
                "action": d["action"],
            }
        )
    return out
