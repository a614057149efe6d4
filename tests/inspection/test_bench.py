"""The inspection mission in the simulated trench: alarms at the right chainage, hold, do-not-enter, report.

World: ``sim/worlds/inspection-30.yaml`` (the bench's straight 30 m channel with a hot
cable joint, a CH4 leak and a water pool). Expected chainages are computed from the world file.
The track slip on on-the-spot turns is switched off here: the bench's SLAM is still dead reckoning,
whose heading after the turn for the way back is off by tens of degrees with slip (see
docs/inspection.md); the outbound leg, which this test checks, does not depend on it.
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
    sets = [
        f"devices.sim.params.world={WORLD}",
        "devices.sim.params.turn_slip=0.0",
        "devices.sim.params.slip_noise=0.0",
        "devices.depth.params.rate_hz=2",
        "fusion.params.navigation_type=null",  # the built-in follower (wall centring)
        "fusion.params.length_m=22",
        "observers.view.params.serve=false",
        "mission.duration_s=135",
        "devices.imu.enabled=false",  # dead reckoning does not use it; 200 Hz of messages for nothing
    ]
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
    assert to_states[:5] == ["driving", "at_checkpoint", "driving", "at_checkpoint", "driving"]
    hold = next(t for t in mission.transitions if t["to"] == "alarm_hold")
    after = mission.transitions[mission.transitions.index(hold) + 1]
    assert "ch4" in hold["reason"] and after["t"] - hold["t"] == pytest.approx(15.0, abs=0.3)  # hold_timeout_s
    assert after["to"] == "driving"  # on_hold_timeout: continue
    ret = next(t for t in mission.transitions if t["to"] == "returning")
    assert "do not enter" in ret["reason"]
    assert mission.flooded_from == pytest.approx(world.water[0].start - 1.0, abs=1.0)
    assert "cp-21m" in mission.skipped_checkpoints
    truth = runtime.instances["sim"].sim.stats.as_dict()
    assert truth["collisions"] == 0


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
