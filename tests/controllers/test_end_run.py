"""A navigation policy with ``end_run`` ends the run itself once its mission is over (context.request_stop)."""

from __future__ import annotations

from typing import Any

import pytest
from trenchbot.core.profile import load_profile, validate_profile
from trenchbot.core.runtime import Runtime

from .scripted import nav_profile, registry

OUT_OF_THE_WAY = (9.0, 0.0, 0.1, 0.1)  # the scripted box, against the far wall beyond the goals


def run(profile: dict[str, Any]) -> tuple[Runtime, dict[str, Any]]:
    """Run to the end on its own: no progress callback stops it (unlike scripted.run_mission)."""
    reg = registry()
    runtime = Runtime(validate_profile(profile, registry=reg), registry=reg)
    summary = runtime.run().as_dict()
    assert summary["status"] == "completed", summary["error"]
    return runtime, summary


def with_params(profile: dict[str, Any], **params: Any) -> dict[str, Any]:
    profile["fusion"]["params"].update(params)
    return profile


@pytest.mark.parametrize("after", [0.0, 1.0])
def test_the_run_ends_after_the_goal_is_reached(after: float) -> None:
    profile = with_params(nav_profile("proposed", goal=2.0, box=OUT_OF_THE_WAY, duration=60.0),
                          end_run=True, end_run_after_s=after)
    runtime, summary = run(profile)
    fusion = runtime.fusion
    assert summary["navigation"]["success"] is True
    assert summary["stop_reason"] == "proposed mission over (goal reached)"
    # the loop ends after the cycle that asked: end_run_after_s after the finish, to the control period
    assert summary["sim_time_s"] == pytest.approx(fusion.finish_stamp + after, abs=0.1 + 1e-6)
    assert summary["sim_time_s"] < 20.0


def test_a_mission_given_up_ends_the_run_with_its_reason() -> None:
    # the goal lies beyond the corridor's wall, in cells the map has never seen and the planner may not
    # cross: no plan, and one failed plan is all it may have
    profile = with_params(nav_profile("traditional", goal=2.0, box=OUT_OF_THE_WAY, duration=60.0),
                          goal=[2.0, 3.0], max_plan_failures=1, end_run=True, end_run_after_s=0.5)
    profile["planner"]["params"]["unknown"] = "blocked"
    _, summary = run(profile)
    assert summary["navigation"]["success"] is False
    assert summary["stop_reason"].startswith("traditional mission over (gave up: global planning failed")
    assert summary["sim_time_s"] < 2.0


def test_without_end_run_the_run_goes_on_to_its_duration() -> None:
    # the default: a policy the inspection mission delegates legs to must not end the run after a leg
    runtime, summary = run(nav_profile("proposed", goal=1.0, box=OUT_OF_THE_WAY, duration=9.0))
    assert runtime.fusion.finished and runtime.fusion.finish_stamp < 8.0
    assert summary["sim_time_s"] == pytest.approx(9.0) and "stop_reason" not in summary


def test_bench_nav_ends_its_runs_through_the_policy() -> None:
    profile = load_profile("bench-nav")
    assert profile.fusion.params["end_run"] is True
    assert all(spec.type != "mission-end" for spec in profile.devices.values())
    inspection = load_profile("bench")
    assert not inspection.fusion.params.get("navigation_params", {}).get("end_run", False)
