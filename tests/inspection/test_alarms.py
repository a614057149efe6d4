"""Alarm engine: thresholds, hysteresis, levels, actions, debounce, overrides."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.inspection.alarms import (
    Action,
    AlarmEngine,
    AlarmRule,
    Level,
    Quantity,
    build_rules,
    default_rules,
    summary_alarms,
)


def feed(engine: AlarmEngine, quantity: Quantity, values: list[float]) -> list:
    events = []
    for i, v in enumerate(values):
        events += engine.update(quantity, v, float(i), chainage_m=float(i))
    return events


def test_ch4_raises_at_set_value_and_clears_only_below_clear_value() -> None:
    engine = AlarmEngine()
    events = feed(engine, Quantity.CH4, [0.0, 5.0, 9.99, 10.0, 9.0, 8.5, 10.5, 8.1, 7.9])
    assert [(e.change, e.level, e.time_s) for e in events] == [("raised", "warning", 3.0), ("cleared", None, 8.0)]
    assert events[0].action == Action.STOP_AND_HOLD.value
    assert events[0].chainage_m == 3.0
    assert events[0].threshold == 10.0
    assert events[1].threshold == 8.0  # the clear value


def test_escalation_then_lowering_keeps_the_lower_level() -> None:
    engine = AlarmEngine()
    events = feed(engine, Quantity.CH4, [12.0, 25.0, 17.0, 14.0, 9.0, 7.0])
    assert [(e.change, e.level) for e in events] == [
        ("raised", "warning"),
        ("raised", "danger"),
        ("lowered", "warning"),  # 14 < danger clear (15) but > warning clear (8)
        ("cleared", None),
    ]
    assert events[1].action == Action.RETURN_TO_START.value
    assert events[2].action == Action.NOTE.value  # lowering asks nothing of the mission


def test_a_reading_can_jump_straight_to_danger() -> None:
    engine = AlarmEngine()
    (event,) = feed(engine, Quantity.H2S, [0.0, 30.0])
    assert (event.change, event.level, event.action) == ("raised", "danger", "stop-and-hold")
    assert engine.active() == {"h2s": (Level.DANGER, Action.STOP_AND_HOLD)}


def test_oxygen_alarms_below_and_enrichment_above() -> None:
    engine = AlarmEngine()
    events = feed(engine, Quantity.O2, [20.9, 19.4, 17.9, 18.2, 18.4, 19.6, 19.8, 23.6])
    got = [(e.rule, e.change, e.level) for e in events]
    assert got == [
        ("o2_low", "raised", "warning"),
        ("o2_low", "raised", "danger"),
        ("o2_low", "lowered", "warning"),  # 18.4 >= danger clear 18.3
        ("o2_low", "cleared", None),  # 19.8 >= warning clear 19.7 (19.6 was not enough)
        ("o2_high", "raised", "warning"),
    ]


def test_oscillation_inside_the_hysteresis_band_raises_once() -> None:
    engine = AlarmEngine()
    values = [10.5 if i % 2 else 8.5 for i in range(200)]
    events = feed(engine, Quantity.CH4, values)
    assert len(events) == 1 and events[0].change == "raised"


def test_min_duration_debounces_a_spike() -> None:
    rules = build_rules({"co": {"min_duration_s": 2.0}})
    engine = AlarmEngine(rules)
    assert feed(engine, Quantity.CO, [0.0, 50.0, 0.0, 0.0]) == []  # one-second spike
    engine.reset()
    events = feed(engine, Quantity.CO, [0.0, 50.0, 50.0, 50.0])
    assert [(e.change, e.time_s) for e in events] == [("raised", 3.0)]


def test_nan_readings_are_ignored() -> None:
    engine = AlarmEngine()
    assert feed(engine, Quantity.CH4, [math.nan, math.inf * 0]) == []
    assert engine.update(Quantity.CH4, math.nan, 0.0) == []


def test_every_default_threshold_has_a_source_and_a_confidence_tag() -> None:
    for name, rule in default_rules().items():
        assert rule.thresholds, name
        for t in rule.thresholds:
            assert len(t.source) > 10, (name, t.level)
            assert t.confidence in ("C", "S", "U")
            assert t.clear is not None


def test_defaults_match_the_reference_values() -> None:
    rules = default_rules()
    assert [t.value for t in rules["ch4"].thresholds] == [10.0, 20.0]  # %LEL
    assert [t.value for t in rules["o2_low"].thresholds] == [19.5, 18.0]
    assert [t.value for t in rules["co"].thresholds] == [35.0, 70.0]
    assert [t.value for t in rules["h2s"].thresholds] == [10.0, 20.0]
    assert rules["water_depth"].thresholds[-1].action is Action.DO_NOT_ENTER


def test_overrides_replace_thresholds_and_disable_rules() -> None:
    rules = build_rules(
        {
            "ch4": {"thresholds": [{"level": "warning", "value": 5, "action": "note"}], "hysteresis": 1.0},
            "humidity": {"enabled": False},
            "co_strict": {"quantity": "co", "thresholds": [{"level": "notice", "value": 25, "source": "ACGIH TLV"}]},
        }
    )
    assert "humidity" not in rules
    assert rules["ch4"].thresholds[0].clear == 4.0  # from the hysteresis
    engine = AlarmEngine(rules)
    (event,) = feed(engine, Quantity.CH4, [0.0, 5.0])
    assert event.action == "note"
    co = feed(engine, Quantity.CO, [30.0])
    assert [e.rule for e in co] == ["co_strict"]


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"ch4": {"thresholds": [{"level": "warning", "value": 5, "clear": 6}]}}, "clear value 6"),
        ({"ch4": {"thresholds": [{"level": "danger", "value": 5}, {"level": "warning", "value": 9}]}}, "go up"),
        ({"ch4": {"bogus": 1}}, "alarms.ch4.bogus: unknown key"),
        ({"new_rule": {"thresholds": []}}, "alarms.new_rule.quantity"),
        ({"ch4": 5}, "alarms.ch4"),
        ({"o2_low": {"thresholds": [{"level": "notice", "value": 18}, {"level": "warning", "value": 19}]}}, "decreasing"),
    ],
)
def test_bad_overrides_name_the_rule_and_the_problem(overrides: dict, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        build_rules(overrides)
    assert fragment in str(err.value)


def test_summary_alarms_lists_raises_with_the_required_fields() -> None:
    engine = AlarmEngine()
    events = feed(engine, Quantity.WATER_DEPTH, [0.0, 0.07, 0.01])
    out = summary_alarms(events)
    assert len(out) == 1
    assert set(out[0]) >= {"quantity", "level", "value", "chainage_m", "time_s", "action"}
    assert out[0]["action"] == "do-not-enter" and out[0]["level"] == "danger"


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(min_value=-5, max_value=40, allow_nan=False), min_size=1, max_size=60))
def test_events_are_consistent_with_the_thresholds(values: list[float]) -> None:
    rule = default_rules()["ch4"]
    engine = AlarmEngine({"ch4": rule})
    level = -1
    for i, v in enumerate(values):
        for e in engine.update(Quantity.CH4, v, float(i)):
            new = -1 if e.level is None else [t.level.value for t in rule.thresholds].index(e.level)
            if e.change == "raised":
                assert new > level and v >= rule.thresholds[new].value
            elif e.change == "lowered":
                assert 0 <= new < level and v <= rule.thresholds[level].clear
            else:
                assert new == -1 and v <= rule.thresholds[0].clear
            level = new
        # the engine's state is the one a fresh evaluation with hysteresis gives
        active = engine.active().get("ch4")
        assert (active[0].value if active else None) == (rule.thresholds[level].level.value if level >= 0 else None)


def test_rule_model_rejects_misordered_levels_directly() -> None:
    with pytest.raises(ValueError):
        AlarmRule(quantity=Quantity.CH4, thresholds=[{"level": "warning", "value": 10}, {"level": "warning", "value": 20}])
