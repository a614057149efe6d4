"""The depth camera's first frames arrive after the LIDAR's: the SLAM must not rotate its map then.

Closed loop in the simulated trench (bench-nav: LIDAR + depth camera fused, adaptive SLAM). The
first keyframe holds LIDAR returns only; the depth returns that appear next (cable trays, closer
than the walls) used to pull the registration by 1.4-1.8 degrees, an error every later keyframe
kept (0.6-1.4 m off at 20-30 m in Table 2). By default the depth returns are not registered at all
(``registration_sources: lidar``); with ``all`` the new-source test is what keeps the heading.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime
from trenchbot.plugins.controllers.table2 import make_cases, prepare_case


def heading_errors_deg(folder: Path, overrides: list[str]) -> tuple[np.ndarray, dict]:
    # Table 2's 30 m channel, start/goal pair 2 (a worker walks towards the robot), as eval table2 runs it
    case = next(c for c in make_cases(pairs=3, repeats=1, channels=[30], fusions=["proposed"]) if c.pair == 2)
    world, _, start, goal = prepare_case(case, folder)
    profile = load_profile("bench-nav", [f"seed={case.seed}", "mission.duration_s=4",
                                         f"fusion.params.goal=[{goal[0]}, {goal[1]}]",
                                         f"fusion.params.initial_pose=[{start[0]}, {start[1]}, {start[2]}]",
                                         *overrides], shortcuts={"world": str(world)})
    runtime = Runtime(profile)
    runtime.run()
    sim = runtime.instances["sim"].sim
    slam = runtime.slam
    errors = [math.degrees(math.remainder(p.pose.yaw - sim.state_at(p.header.stamp).yaw, math.tau))
              for p in slam.trajectory()]
    return np.abs(np.array(errors)), slam.metrics()


def test_lidar_only_registration_does_not_rotate_the_map(tmp_path: Path) -> None:
    errors, metrics = heading_errors_deg(tmp_path, [])
    assert len(errors) >= 35
    assert metrics["source_keyframes"] == 0  # the depth returns are mapped, never registered
    assert errors.max() < 0.4, f"heading error up to {errors.max():.2f} deg"


def test_a_source_that_starts_late_does_not_rotate_the_map(tmp_path: Path) -> None:
    errors, metrics = heading_errors_deg(tmp_path, ["slam.params.registration_sources=all"])
    assert len(errors) >= 35
    assert metrics["source_keyframes"] >= 1  # the depth camera did start after the first keyframe
    assert errors.max() < 0.4, f"heading error up to {errors.max():.2f} deg"


def test_registering_the_new_source_at_once_is_what_rotated_it(tmp_path: Path) -> None:
    # the check above can fail: with the mechanism off, the same start rotates the map
    errors, metrics = heading_errors_deg(tmp_path, ["slam.params.registration_sources=all",
                                                  "slam.params.new_source_beams=100000"])
    assert metrics["source_keyframes"] == 0
    assert errors.max() > 0.8
