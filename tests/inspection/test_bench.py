"""The inspection mission in the simulated trench: alarms at the right chainage, hold, do-not-enter,
return to the start, report.

World: ``sim/worlds/inspection-30.yaml`` (the bench's straight 30 m channel with a hot cable joint, a
CH4 leak, a water pool and a worker who stands in the robot's way). The bench profile as shipped:
adaptive SLAM, each leg driven by the paper's proposed fusion. Expected chainages are computed from
the world file.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

WORLD = Path(__file__).resolve().parents[2] / "sim" / "worlds" / "inspection-30.yaml"
sim_world = pytest.importorskip("trenchbot.sim.world", reason="the simulator (trenchbot.sim) is not available")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    from trenchbot.core.profile import load_profile
    from trenchbot.core.runtime import Runtime

    out = tmp_path_factory.mktemp("bench")
    sets = [f"devices.sim.params.world={WORLD}", "observers.view.params.serve=false"]
    profile = load_profile("bench", sets)
    runtime = Runtime(profile, output_dir=out)
    runtime.run()
    return runtime, out, sim_world.load_world(WORLD)


def first(alarms: list[dict], quantity: str, level: str) -> dict:
    found = [a for a in alarms if a["quantity"] == quantity and a["level"] == level]
    assert found, f"no {quantity} {level} alarm in {alarms}"
    return found[0]


def test_alarms_are_raised_at_the_right_chainage(bench_run) -> None:
    runtime, out, world = bench_run
    assert runtime.summary.status == "completed", runtime.summary.error
    alarms = json.loads((out / "summary.json").read_text())["alarms"]
    gas = world.gas.sources[0]
    ch4_expected = gas.at - gas.spread * math.sqrt(2 * math.log(gas.peak / 10.0))  # the warning level
    assert first(alarms, "ch4", "warning")["chainage_m"] == pytest.approx(ch4_expected, abs=1.0)
    assert first(alarms, "water_depth", "danger")["chainage_m"] == pytest.approx(world.water[0].start, abs=1.0)
    assert first(alarms, "ir_hotspot", "warning")["chainage_m"] == pytest.approx(world.temperature.hot_spots[0].at,
                                                                                 abs=1.0)
    h = world.humidity
    notice_at = world.water[0].start - (h.near_water_percent - 90.0) / (h.near_water_percent - h.ambient_percent) * h.water_reach
    assert first(alarms, "humidity", "notice")["chainage_m"] == pytest.approx(notice_at, abs=1.0)
    for a in alarms:
        assert set(a) >= {"quantity", "level", "value", "chainage_m", "time_s", "action"}


def test_the_mission_holds_then_refuses_the_flooded_section(bench_run) -> None:
    runtime, _, world = bench_run
    mission = runtime.instances["fusion"]
    to_states = [t["to"] for t in mission.transitions]
    route = [s for s in to_states if s != "avoiding"]  # the worker (or a DWA episode) may interrupt a leg
    route = [s for i, s in enumerate(route) if i == 0 or s != route[i - 1]]
    assert route[:5] == ["driving", "at_checkpoint", "driving", "at_checkpoint", "driving"]
    hold = next(t for t in mission.transitions if t["to"] == "alarm_hold")
    after = mission.transitions[mission.transitions.index(hold) + 1]
    assert "ch4" in hold["reason"] and after["t"] - hold["t"] == pytest.approx(15.0, abs=0.3)  # hold_timeout_s
    assert after["to"] == "driving"  # on_hold_timeout: continue
    ret = next(t for t in mission.transitions if t["to"] == "returning")
    assert "do not enter" in ret["reason"]
    assert mission.flooded_from == pytest.approx(world.water[0].start - 1.0, abs=1.0)
    assert "cp-26m" in mission.skipped_checkpoints  # beyond the water
    truth = runtime.instances["sim"].sim.stats.as_dict()
    assert truth["collisions"] == 0


def test_the_mission_meets_the_worker_and_comes_back_to_the_start(bench_run) -> None:
    runtime, out, _ = bench_run
    mission = runtime.instances["fusion"]
    to_states = [t["to"] for t in mission.transitions]
    assert "avoiding" in to_states and to_states[-1] == "done"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "inspection mission done: back at the start"
    assert summary["success"] is True and summary["collisions"] == 0
    assert abs(runtime.instances["sim"].sim.state_at(summary["sim_time_s"]).x - 1.0) < 0.5  # the world's start


def test_grades_and_the_report(bench_run) -> None:
    _, out, _ = bench_run
    summary = json.loads((out / "summary.json").read_text())
    grades = {g["start_m"]: g["grade"] for g in summary["grades"]}
    assert grades[10.0] in ("C", "D") and grades[20.0] == "D"  # CH4 warning; water past the wading limit
    assert grades[0.0] == "A"
    html = (out / "report.html").read_text()
    for section in ("route-map", "readings", "anomalies", "grades", "navigation"):
        assert f"id='{section}'" in html
    assert (out / "inspection" / "operator.rrd").stat().st_size > 10_000
