"""Route chainage and the per-segment condition assessment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.errors import ConfigError
from trenchbot.plugins.inspection.alarms import default_rules
from trenchbot.plugins.inspection.assessment import GradingConfig, Reading, grade_segments, severity
from trenchbot.plugins.inspection.route import Route

# --------------------------------------------------------------------------- route


def test_chainage_on_an_l_shaped_route() -> None:
    route = Route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]), start_chainage=2.0)
    assert route.length == 15.0 and route.end_chainage == 17.0
    assert route.chainage(4.0, 0.3) == pytest.approx(6.0)
    assert route.chainage(10.2, 3.0) == pytest.approx(15.0)
    assert route.chainage(-1.0, 0.0) == pytest.approx(1.0)  # before the start: extrapolated
    assert route.chainage(10.0, 7.0) == pytest.approx(19.0)  # past the end
    for c in (2.0, 5.5, 12.0, 16.9):
        x, y = route.point_at(c)
        assert route.chainage(x, y) == pytest.approx(c)
    pts = route.between(17.0, 2.0, step=0.5)
    assert np.allclose(pts[0], [10.0, 5.0]) and np.allclose(pts[-1], [0.0, 0.0])
    assert any(np.allclose(p, [10.0, 0.0]) for p in pts)  # keeps the corner
    assert route.heading_at(14.0) == pytest.approx(math.pi / 2)


def test_vectorised_chainage_matches_scalar() -> None:
    route = Route.straight(20.0, start=(1.0, 2.0), heading_rad=0.3)
    xy = np.random.default_rng(0).uniform(-5, 25, (50, 2))
    assert np.allclose(route.chainages(xy), [route.chainage(*p) for p in xy])


def test_bad_routes_are_config_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="at least two"):
        Route(np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="equal consecutive"):
        Route(np.array([[0, 0], [0, 0], [1, 0]], dtype=float))
    bad = tmp_path / "r.yaml"
    bad.write_text("nope: 1\n")
    with pytest.raises(ConfigError, match="points"):
        Route.from_file(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        Route.from_file(tmp_path / "missing.yaml")
    good = tmp_path / "g.yaml"
    good.write_text("points: [[0, 0], [5, 0]]\nstart_chainage: 3\n")
    assert Route.from_file(good).end_chainage == 8.0


# --------------------------------------------------------------------------- severity


def test_severity_scale() -> None:
    rules = default_rules()
    ch4 = rules["ch4"]  # warning 10, danger 20
    assert severity(ch4, 0.0) == 0.0
    assert severity(ch4, 9.99) == 0.0
    assert severity(ch4, 10.0) == 2.0
    assert severity(ch4, 15.0) == pytest.approx(2.5)
    assert severity(ch4, 20.0) == 3.0
    assert severity(ch4, 80.0) == 3.0
    o2 = rules["o2_low"]  # below: warning 19.5, danger 18
    assert severity(o2, 20.9) == 0.0
    assert severity(o2, 18.75) == pytest.approx(2.5)
    hot = rules["ir_hotspot"]  # notice 11, warning 21, danger 40
    assert severity(hot, 16.0) == pytest.approx(1.5)


# --------------------------------------------------------------------------- grading


def clean_run(length: float = 20.0, step: float = 0.1) -> list[Reading]:
    out = []
    for c in np.arange(0.0, length, step):
        out += [Reading("ch4", 0.0, c), Reading("o2", 20.9, c), Reading("temperature", 18.0, c),
                Reading("humidity", 70.0, c), Reading("water_depth", 0.0, c)]
    return out


def test_clean_trench_grades_a_everywhere() -> None:
    grades = grade_segments(clean_run())
    assert [g.grade for g in grades] == ["A"] * 4
    assert [g.start_m for g in grades] == [0.0, 5.0, 10.0, 15.0]
    assert all(g.score == 0.0 and g.worst_level is None for g in grades)


def test_a_gas_pocket_grades_its_segment_only() -> None:
    readings = [*clean_run(), Reading("ch4", 12.0, 11.0), Reading("ch4", 14.0, 11.5)]
    grades = grade_segments(readings, alarm_chainages=[11.0])
    assert [g.grade for g in grades] == ["A", "A", "C", "A"]  # warning -> at least C
    g = grades[2]
    assert g.worst["ch4"] == 14.0 and g.groups["air"] == pytest.approx(2.4)
    assert g.score == pytest.approx(0.4 * 2.4)  # air weight 0.4, others 0
    assert g.alarms == 1 and g.worst_level == "warning"


def test_danger_forces_grade_d_and_the_floor_can_be_switched_off() -> None:
    readings = [*clean_run(10.0), Reading("h2s", 25.0, 2.0)]
    assert grade_segments(readings)[0].grade == "D"
    cfg = GradingConfig(worst_case_floor=False)
    g = grade_segments(readings, config=cfg)[0]
    assert g.score == pytest.approx(0.4 * 3.0) and g.grade == "C"  # 1.2 in [1.0, 2.0)


def test_weights_change_the_score() -> None:
    readings = [*clean_run(5.0), Reading("humidity", 96.0, 1.0)]
    light = grade_segments(readings)[0].score
    heavy = grade_segments(readings, config=GradingConfig(weights={"air": 0.1, "thermal": 0.1, "humidity": 0.8,
                                                                   "water": 0.0}))[0].score
    assert heavy > light > 0


def test_wet_extent_raises_the_water_severity() -> None:
    readings = [Reading("water_depth", 0.02 if c >= 1.0 else 0.0, c) for c in np.arange(0.0, 5.0, 0.05)]
    g = grade_segments(readings)[0]
    assert g.wet_fraction == pytest.approx(0.8, abs=0.03)
    assert g.groups["water"] == pytest.approx(np.interp(g.wet_fraction, [0.6, 0.9], [2.0, 3.0]))


def test_readings_outside_the_route_go_to_the_end_segments() -> None:
    grades = grade_segments([Reading("ch4", 0.0, -0.5), Reading("ch4", 12.0, 10.4)], extent_m=10.0)
    assert len(grades) == 3 and grades[0].readings == 1
    # only air data in the last segment: the score is the air severity itself
    assert grades[2].score == pytest.approx(2.2) and grades[2].grade == "D"


def test_grading_config_validation() -> None:
    with pytest.raises(ValueError, match="unknown groups"):
        GradingConfig(weights={"nope": 1.0})
    with pytest.raises(ValueError, match="increasing"):
        GradingConfig(grade_bounds=(1.0, 0.5, 2.0))
