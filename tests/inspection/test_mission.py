"""The mission state machine on the loopback corridor, with a known environment along x.

The loopback chassis is ideal (no slip), so SLAM (dead reckoning) chainage equals the field's x and
the expected alarm chainages are analytic.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError
from trenchbot.core.plugin import PluginKind
from trenchbot.plugins.inspection.mission import InspectionMission
from trenchbot.plugins.inspection.record import read_record


def states(runtime) -> list[str]:
    mission = runtime.instances["fusion"]
    return [mission.transitions[0]["from"]] + [t["to"] for t in mission.transitions]


def gauss_crossing(at: float, peak: float, spread: float, level: float) -> float:
    """Where a Gaussian bump first reaches ``level`` on the way towards its centre."""
    return at - spread * math.sqrt(2 * math.log(peak / level))


@pytest.fixture(scope="module")
def patrol(run_mission, tmp_path_factory):
    out = tmp_path_factory.mktemp("patrol")
    mission = {"length_m": 8.0, "checkpoint_every_m": 4.0, "checkpoint_sample_s": 2.0}
    return run_mission(out, {}, mission, duration=110.0), out


def test_patrol_visits_checkpoints_returns_and_logs_every_transition(patrol) -> None:
    runtime, out = patrol
    assert runtime.summary.status == "completed"
    assert states(runtime) == ["idle", "driving", "at_checkpoint", "driving", "returning", "done"]
    mission = runtime.instances["fusion"]
    assert mission.done_checkpoints == ["cp-4m"]
    at_cp = mission.transitions[1]
    assert at_cp["chainage_m"] == pytest.approx(4.0, abs=0.16)
    left = mission.transitions[2]
    assert left["t"] - at_cp["t"] == pytest.approx(2.0, abs=0.25)  # sampled for sample_s
    assert mission.transitions[3]["chainage_m"] == pytest.approx(8.0, abs=0.16)  # route end
    record = read_record(out)
    assert record.complete
    assert [s["to"] for s in record.states] == states(runtime)[1:]
    labels = {(f["kind"], f["label"]) for f in record.frames}
    assert ("ir", "cp-4m") in labels and ("hd", "cp-4m") in labels
    assert all((record.folder / f["file"]).is_file() for f in record.frames)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True and summary["alarms"] == []
    assert summary["mission"]["state"] == "done"
    assert [g["grade"] for g in summary["grades"]] == ["A", "A"]
    assert summary["path_length_m"] == pytest.approx(16.0, abs=0.6)


@pytest.fixture(scope="module")
def gas_hold_clears(run_mission, tmp_path_factory):
    out = tmp_path_factory.mktemp("hold")
    env = {"gas": [["CH4", 5.0, 14.0, 0.8]], "gas_off_after_s": 40.0}
    return run_mission(out, env, {"length_m": 8.0}, duration=125.0), out


def test_stop_and_hold_resumes_when_the_alarm_clears(gas_hold_clears) -> None:
    runtime, _ = gas_hold_clears
    assert states(runtime) == ["idle", "driving", "alarm_hold", "driving", "returning", "done"]
    mission = runtime.instances["fusion"]
    hold, resume = mission.transitions[1], mission.transitions[2]
    assert "ch4 warning" in hold["reason"]
    assert hold["chainage_m"] == pytest.approx(gauss_crossing(5.0, 14.0, 0.8, 10.0), abs=0.15)
    assert resume["t"] == pytest.approx(40.0, abs=0.5)  # the gas went at 40 s
    alarms = runtime.instances["monitor"].summary_fields()["alarms"]
    assert [(a["quantity"], a["level"], a["action"]) for a in alarms] == [("ch4", "warning", "stop-and-hold")]
    assert alarms[0]["chainage_m"] == pytest.approx(gauss_crossing(5.0, 14.0, 0.8, 10.0), abs=0.1)


def test_hold_timeout_returns_to_start_and_skips_the_rest(run_mission, tmp_path: Path) -> None:
    env = {"gas": [["CH4", 5.0, 14.0, 0.8]]}
    mission = {"length_m": 8.0, "hold_timeout_s": 10.0, "checkpoints": [{"chainage_m": 6.0}]}
    runtime = run_mission(tmp_path, env, mission, duration=60.0)
    assert states(runtime) == ["idle", "driving", "alarm_hold", "returning", "done"]
    m = runtime.instances["fusion"]
    assert m.transitions[2]["t"] - m.transitions[1]["t"] == pytest.approx(10.0, abs=0.3)
    assert m.skipped_checkpoints == ["cp-6m"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["mission"]["checkpoints_skipped"] == ["cp-6m"]
    assert summary["grades"][0]["grade"] in ("C", "D")


def test_danger_level_returns_at_once(run_mission, tmp_path: Path) -> None:
    # the warning only notes (override), so the robot drives on into the danger level
    env = {"gas": [["CH4", 5.0, 30.0, 0.5]]}
    monitor = {"alarms": {"ch4": {"thresholds": [
        {"level": "warning", "value": 10, "clear": 8, "action": "note"},
        {"level": "danger", "value": 20, "clear": 15, "action": "return-to-start"},
    ]}}}
    runtime = run_mission(tmp_path, env, {"length_m": 8.0}, duration=60.0, monitor=monitor)
    assert states(runtime) == ["idle", "driving", "returning", "done"]
    turn = runtime.instances["fusion"].transitions[1]
    assert "ch4 danger" in turn["reason"]
    assert turn["chainage_m"] == pytest.approx(gauss_crossing(5.0, 30.0, 0.5, 20.0), abs=0.15)
    alarms = runtime.instances["monitor"].summary_fields()["alarms"]
    assert [a["level"] for a in alarms if a["quantity"] == "ch4"][:2] == ["warning", "danger"]


def test_flooded_section_is_not_entered(run_mission, tmp_path: Path) -> None:
    env = {"water": [[6.0, 20.0, 0.08]]}
    mission = {"length_m": 12.0, "checkpoints": [{"chainage_m": 4.0, "sample_s": 1.0}, {"chainage_m": 9.0}]}
    runtime = run_mission(tmp_path, env, mission, duration=90.0)
    assert states(runtime) == ["idle", "driving", "at_checkpoint", "driving", "returning", "done"]
    m = runtime.instances["fusion"]
    assert m.flooded_from == pytest.approx(5.0, abs=0.15)
    assert m.skipped_checkpoints == ["cp-9m"]
    assert m._furthest < 6.3  # stopped at the water's edge, never drove through it
    alarms = runtime.instances["monitor"].summary_fields()["alarms"]
    water = [a for a in alarms if a["quantity"] == "water_depth"]
    # the pool's edge is a step: straight from dry to 80 mm, past the wading limit
    assert [(a["level"], a["action"]) for a in water] == [("danger", "do-not-enter")]
    assert water[0]["chainage_m"] == pytest.approx(6.0, abs=0.1)


def test_a_run_that_ends_early_aborts_the_mission(run_mission, tmp_path: Path) -> None:
    runtime = run_mission(tmp_path, {}, {"length_m": 30.0}, duration=10.0)
    assert states(runtime) == ["idle", "driving", "aborted"]
    assert "run ended" in runtime.instances["fusion"].transitions[-1]["reason"]
    record = read_record(tmp_path)
    assert record.states[-1]["to"] == "aborted"


def test_checkpoints_off_the_route_are_rejected() -> None:
    mission = InspectionMission({"length_m": 5.0, "checkpoints": [{"chainage_m": 7.0}]}, context=RuntimeContext())
    with pytest.raises(ConfigError, match=r"checkpoints\.0.*off the route"):
        mission.configure()


def test_unknown_navigation_policy_is_a_config_error() -> None:
    from trenchbot.core.errors import UnknownPluginError

    mission = InspectionMission({"navigation_type": "no-such-policy"}, context=RuntimeContext())
    with pytest.raises((ConfigError, UnknownPluginError)):
        mission.configure()


def test_legs_are_delegated_to_the_proposed_fusion_policy(tmp_path: Path) -> None:
    """The mission drives each leg through the paper's fusion (plugins/controllers) by set_goal."""
    from inspection_support import inspection_profile, registry_with_fakes
    from trenchbot.core.profile import validate_profile
    from trenchbot.core.runtime import Runtime

    registry = registry_with_fakes()
    if "proposed" not in registry.names(PluginKind.FUSION):
        pytest.skip("the 'proposed' fusion policy is not registered")
    mission = {"length_m": 8.0, "checkpoint_every_m": 4.0, "checkpoint_sample_s": 1.0, "hold_timeout_s": 5.0,
               "on_hold_timeout": "continue", "navigation_type": "proposed"}
    profile = inspection_profile({"gas": [["CH4", 5.0, 14.0, 0.8]]}, mission, duration=110.0)
    profile["devices"]["lidar"]["params"] = {"beams": 360, "rate_hz": 10}
    profile["slam"]["params"] = {"map_every": 2, "resolution": 0.05}
    profile["planner"] = {"type": "forward-astar"}
    profile["controllers"] = {"tracker": {"type": "pid-tracker"}, "dwa": {"type": "dwa"}}
    profile["mission"]["control_rate_hz"] = 10
    runtime = Runtime(validate_profile(profile, registry=registry), registry=registry, output_dir=tmp_path)
    runtime.run()
    assert states(runtime) == ["idle", "driving", "at_checkpoint", "driving", "alarm_hold", "driving", "returning",
                               "done"]
    stats = runtime.instances["fusion"].stats()
    assert stats["navigation"] == "proposed" and stats["legs"] == 3
    # a leg ends when the mission sees its target chainage or the policy reports its goal reached
    assert all(leg["failure"] is None for leg in stats["leg_stats"]), stats["leg_stats"]
    assert [leg["target_chainage_m"] for leg in stats["leg_stats"]] == [4.0, 8.0, 0.0]
    assert stats["tracking_error_m"] < 0.10
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] is True and summary["tracking_error_m"] == stats["tracking_error_m"]


class _FlakyNavigation:
    """A delegate whose first ``failures`` legs fail at once (a goal occupied by someone passing)."""

    name = "flaky"

    def __init__(self, failures: int) -> None:
        self.failures = failures
        self.goals: list[tuple[float, float]] = []
        self.finished = self.success = False
        self.failure: str | None = None
        self.mode = "track"

    def set_goal(self, x: float, y: float) -> None:
        self.goals.append((x, y))
        failed = len(self.goals) <= self.failures
        self.finished, self.success = failed, False
        self.failure = "global planning failed: GoalOccupied" if failed else None

    def step(self, inputs):
        from trenchbot.core.messages import VelocityCommand

        return VelocityCommand(inputs.stamp, 0.2, 0.0)

    def stats(self) -> dict:
        return {"failure": self.failure}


def _drive_flaky(failures: int, **params):
    from trenchbot.core.kinds import ControlInput
    from trenchbot.core.messages import Pose2D, VelocityCommand

    mission = InspectionMission({"length_m": 4.0, "checkpoint_every_m": None, "monitor": None, **params},
                                context=RuntimeContext())
    mission.setup()
    mission.monitor = None
    nav = _FlakyNavigation(failures)
    mission.nav = nav
    x = 0.0
    for k in range(400):
        t = 0.1 * k
        if nav.goals and not nav.finished:
            x = min(x + 0.02, 4.0)  # the delegate drives once a leg is planned
        cmd = mission.step(ControlInput(t, Pose2D(x, 0.0, 0.0), VelocityCommand(t, 0.0, 0.0), None))
        assert cmd is not None
        if mission.mission_state.value in ("returning", "done", "aborted"):
            break
    return mission, nav


def test_a_failed_leg_is_planned_again_after_a_pause() -> None:
    mission, nav = _drive_flaky(2, leg_retry_s=1.0)
    assert mission.mission_state.value == "returning"  # the route end was reached
    assert len(nav.goals) == 3 and len(set(nav.goals)) == 1
    assert mission.stats()["leg_retries"] == 2


def test_a_leg_that_keeps_failing_aborts_after_its_retries() -> None:
    mission, nav = _drive_flaky(10, leg_retries=2, leg_retry_s=0.5)
    assert mission.mission_state.value == "aborted" and len(nav.goals) == 3
    assert "GoalOccupied (2 retries)" in mission.transitions[-1]["reason"]
