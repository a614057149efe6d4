"""Condition assessment: a grade per trench segment from the readings, the hot spots and the water.

Method (documented in docs/inspection.md; every number is a parameter of :class:`GradingConfig`):

1. The route is cut into segments of ``segment_m`` of chainage (default 5 m).
2. For each alarm rule, the segment's worst reading (``max`` for a rule ``above``, ``min`` for
   ``below``; or a percentile, ``statistic``) gets a **severity** on a 0-3 scale: 0 below the
   rule's first threshold, the level's rank at each threshold (notice 1, warning 2, danger 3),
   linear between thresholds, 3 beyond danger.
3. Rules are grouped as the Frontiers paper (Jia et al. 2022) groups them: ``air`` (O2, CH4, CO,
   H2S), ``thermal`` (air temperature, IR hot spots), ``humidity`` and ``water``. A group's
   severity is the worst of its rules; ``water`` also takes the wet extent (fraction of the
   segment's length with standing water, the paper's "surface area") on its own thresholds.
4. The segment score is the weighted mean of the group severities that have data
   (``weights``); the grade is A (good), B (fair), C (poor) or D (bad) from ``grade_bounds``.
   With ``worst_case_floor`` a segment whose worst level was notice / warning / danger is graded
   at least B / C / D, so a weighted mean never hides one dangerous quantity.

One code path grades a run: :func:`graded_reading` says which reading (as the monitor emits it
and the record stores it) counts, and :func:`compute_grades` grades them. The monitor's
``summary.json`` and ``trenchbot report`` both call the two, so they always agree. A reading counts
when its value and chainage are finite and it is not marked ``graded: false`` (an IR hot spot seen
too far away to place, tagged ``far``, or not placed at all, is not graded: its chainage is the
robot's, metres from the spot).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from trenchbot.plugins.inspection.alarms import AlarmRule, Quantity, default_rules

GRADES = ("A", "B", "C", "D")
GRADE_MEANING = {"A": "good", "B": "fair", "C": "poor", "D": "bad"}


def _default_groups() -> dict[str, list[str]]:
    return {
        "air": ["o2_low", "o2_high", "ch4", "co", "h2s"],
        "thermal": ["temperature", "ir_hotspot"],
        "humidity": ["humidity"],
        "water": ["water_depth"],
    }


class GradingConfig(BaseModel):
    """Parameters of the condition assessment (module docstring)."""

    model_config = ConfigDict(extra="forbid")

    segment_m: float = Field(5.0, gt=0, description="segment length, m of chainage")
    statistic: Literal["max", "p95", "p90"] = Field("max", description="worst reading of a segment")
    groups: dict[str, list[str]] = Field(default_factory=_default_groups)
    weights: dict[str, float] = Field(
        default_factory=lambda: {"air": 0.4, "thermal": 0.3, "humidity": 0.1, "water": 0.2}
    )
    grade_bounds: tuple[float, float, float] = Field(
        (0.5, 1.0, 2.0), description="score upper bounds of A, B, C; D above"
    )
    worst_case_floor: bool = True
    wet_depth_m: float = Field(0.01, ge=0, description="water deeper than this counts as wet floor")
    wet_extent: tuple[float, float, float] = Field(
        (0.3, 0.6, 0.9), description="wet fraction of a segment for water severity 1, 2, 3 (assumption)"
    )

    @model_validator(mode="after")
    def _check(self) -> GradingConfig:
        unknown = set(self.weights) - set(self.groups)
        if unknown:
            raise ValueError(f"weights for unknown groups: {sorted(unknown)}")
        if any(w < 0 for w in self.weights.values()):
            raise ValueError("weights must be >= 0")
        b = self.grade_bounds
        if not b[0] < b[1] < b[2]:
            raise ValueError("grade_bounds must be increasing")
        return self


@dataclass(slots=True)
class Reading:
    quantity: str
    value: float
    chainage_m: float


def graded_reading(fields: Mapping[str, Any]) -> Reading | None:
    """The :class:`Reading` a reading record (``quantity``, ``value``, ``chainage_m``...) contributes to
    the grades, or None when it does not count (no finite value or chainage, ``graded: false`` or
    ``far: true``)."""
    if fields.get("graded") is False or fields.get("far") is True:
        return None
    quantity, value, chainage = fields.get("quantity"), fields.get("value"), fields.get("chainage_m")
    if quantity is None or isinstance(value, bool) or isinstance(chainage, bool):
        return None
    try:
        v, ch = float(value), float(chainage)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(v) and math.isfinite(ch)):
        return None
    return Reading(getattr(quantity, "value", str(quantity)), v, ch)


def compute_grades(
    readings: Iterable[Reading],
    *,
    rules: Mapping[str, AlarmRule] | None = None,
    config: GradingConfig | None = None,
    alarm_chainages: Sequence[float] = (),
    extent_m: float | None = None,
) -> list[dict[str, Any]]:
    """The grades of a run as written to ``summary.json`` and shown in ``report.html``."""
    return [g.as_dict() for g in grade_segments(readings, rules=rules, config=config,
                                                alarm_chainages=alarm_chainages, extent_m=extent_m)]


@dataclass
class SegmentGrade:
    index: int
    start_m: float
    end_m: float
    grade: str
    score: float
    groups: dict[str, float | None]
    worst: dict[str, float]
    worst_level: str | None
    readings: int
    alarms: int
    wet_fraction: float | None = None
    rule_severity: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "segment": self.index,
            "start_m": self.start_m,
            "end_m": self.end_m,
            "grade": self.grade,
            "meaning": GRADE_MEANING[self.grade],
            "score": round(self.score, 4),
            "groups": {k: (None if v is None else round(v, 4)) for k, v in self.groups.items()},
            "worst": self.worst,
            "worst_level": self.worst_level,
            "readings": self.readings,
            "alarms": self.alarms,
            "wet_fraction": self.wet_fraction,
        }


def severity(rule: AlarmRule, value: float) -> float:
    """0-3 severity of ``value`` under ``rule`` (module docstring, step 2)."""
    if not math.isfinite(value) or not rule.thresholds:
        return 0.0
    sign = 1.0 if rule.direction == "above" else -1.0
    v = sign * value
    sets = [sign * t.value for t in rule.thresholds]
    ranks = [float(t.level.rank) for t in rule.thresholds]
    if v < sets[0]:
        return 0.0
    for i in range(len(sets) - 1):
        if v < sets[i + 1]:
            return float(ranks[i] + (ranks[i + 1] - ranks[i]) * (v - sets[i]) / (sets[i + 1] - sets[i]))
    return ranks[-1]


def _worst(values: np.ndarray, direction: str, statistic: str) -> float:
    if statistic == "max":
        return float(values.max() if direction == "above" else values.min())
    q = 95 if statistic == "p95" else 90
    return float(np.percentile(values, q if direction == "above" else 100 - q))


def grade_segments(
    readings: Iterable[Reading],
    *,
    rules: Mapping[str, AlarmRule] | None = None,
    config: GradingConfig | None = None,
    alarm_chainages: Sequence[float] = (),
    extent_m: float | None = None,
) -> list[SegmentGrade]:
    """Grade every segment from chainage 0 to the furthest reading (or ``extent_m``)."""
    cfg = config or GradingConfig()
    rules = dict(rules) if rules is not None else default_rules()
    by_q: dict[str, tuple[list[float], list[float]]] = {}
    for r in readings:
        if math.isfinite(r.value) and math.isfinite(r.chainage_m):
            vals, chs = by_q.setdefault(r.quantity, ([], []))
            vals.append(r.value)
            chs.append(r.chainage_m)
    arrays = {q: (np.asarray(v), np.asarray(c)) for q, (v, c) in by_q.items()}
    furthest = max((float(c.max()) for _, c in arrays.values() if c.size), default=0.0)
    extent = max(extent_m or 0.0, furthest)
    n_seg = max(1, math.ceil(extent / cfg.segment_m - 1e-9))
    # segment of every reading: before chainage 0 -> the first, past the end -> the last
    seg_of = {q: np.clip(np.floor(c / cfg.segment_m).astype(int), 0, n_seg - 1) for q, (_, c) in arrays.items()}
    alarm_ch = np.asarray(list(alarm_chainages), dtype=float)
    alarm_seg = np.clip(np.floor(alarm_ch / cfg.segment_m).astype(int), 0, n_seg - 1) if alarm_ch.size else alarm_ch
    rule_to_group = {r: g for g, names in cfg.groups.items() for r in names}
    out: list[SegmentGrade] = []
    for k in range(n_seg):
        lo, hi = k * cfg.segment_m, (k + 1) * cfg.segment_m
        rule_sev: dict[str, float] = {}
        worst: dict[str, float] = {}
        for name, rule in rules.items():
            if name not in rule_to_group or rule.quantity.value not in arrays:
                continue
            q_vals, _ = arrays[rule.quantity.value]
            mask = seg_of[rule.quantity.value] == k
            if not mask.any():
                continue
            w = _worst(q_vals[mask], rule.direction, cfg.statistic)
            worst[name] = round(w, 4)
            rule_sev[name] = severity(rule, w)
        count = int(sum(np.count_nonzero(s == k) for s in seg_of.values()))
        groups: dict[str, float | None] = {}
        for g, names in cfg.groups.items():
            sev = [rule_sev[n] for n in names if n in rule_sev]
            groups[g] = max(sev) if sev else None
        wet_fraction = None
        if Quantity.WATER_DEPTH.value in arrays:
            w_vals, w_chs = arrays[Quantity.WATER_DEPTH.value]
            in_seg = seg_of[Quantity.WATER_DEPTH.value] == k
            if in_seg.any():
                bins = np.floor((w_chs[in_seg] - lo) / 0.1).astype(int)
                seen = np.unique(bins)
                wet = np.unique(bins[w_vals[in_seg] > cfg.wet_depth_m])
                wet_fraction = float(len(wet) / max(1, len(seen)))
                ext = cfg.wet_extent
                s_ext = float(np.interp(wet_fraction, [0.0, ext[0], ext[1], ext[2]], [0.0, 1.0, 2.0, 3.0]))
                if wet_fraction < ext[0]:
                    s_ext = 0.0
                if "water" in groups:
                    groups["water"] = max(groups["water"] or 0.0, s_ext)
        present = [(cfg.weights.get(g, 0.0), s) for g, s in groups.items() if s is not None]
        wsum = sum(w for w, _ in present)
        score = sum(w * s for w, s in present) / wsum if wsum > 0 else 0.0
        grade_i = int(np.searchsorted(np.asarray(cfg.grade_bounds), score, side="right"))
        top = max(rule_sev.values(), default=0.0)
        worst_level = None
        if top >= 1:
            worst_level = ("notice", "warning", "danger")[min(2, math.floor(top + 1e-9) - 1)]
        if cfg.worst_case_floor and top >= 1:
            grade_i = max(grade_i, min(3, math.floor(top + 1e-9)))
        n_alarms = int(np.count_nonzero(alarm_seg == k)) if alarm_ch.size else 0
        out.append(
            SegmentGrade(
                index=k,
                start_m=round(lo, 3),
                end_m=round(hi, 3),
                grade=GRADES[grade_i],
                score=score,
                groups=groups,
                worst=worst,
                worst_level=worst_level,
                readings=count,
                alarms=n_alarms,
                wet_fraction=wet_fraction,
                rule_severity=rule_sev,
            )
        )
    return out
