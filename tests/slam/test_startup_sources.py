"""The depth camera's first frames arrive after the LIDAR's: the SLAM must not rotate its map then.

Closed loop in the simulated trench (bench-nav: LIDAR + depth camera fused, adaptive SLAM). The
first keyframe holds LIDAR returns only; the depth returns that appear next (cable trays, closer
than the walls) used to pull the registration by 1.4-1.8 degrees, an error every later keyframe
kept (0.6-1.4 m off at 20-30 m in Table 2). The new-source test (a source the keyframe lacks is left
out of that scan's registration) keeps the heading; with ``registration_sources: lidar`` the depth
returns are never registered. The last two tests show why that is an option and not the fix: the
registered depth returns shorten the motion along the trench (docs/slam.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from trenchbot.core.profile import load_profile
from trenchbot.core.runtime import Runtime
from trenchbot.plugins.controllers.table2 import make_cases, prepare_case


def table2_start(folder: Path, overrides: list[str], duration_s: float) -> tuple[Runtime, tuple[float, float, float]]:
    # Table 2's 30 m channel, start/goal pair 2 (a worker walks towards the robot), as eval table2 runs it
    case = next(c for c in make_cases(pairs=3, repeats=1, channels=[30], fusions=["proposed"]) if c.pair == 2)
    world, _, start, goal = prepare_case(case, folder)
    profile = load_profile("bench-nav", [f"seed={case.seed}", f"mission.duration_s={duration_s}",
                                         f"fusion.params.goal=[{goal[0]}, {goal[1]}]",
                                         f"fusion.params.initial_pose=[{start[0]}, {start[1]}, {start[2]}]",
                                         *overrides], shortcuts={"world": str(world)})
    runtime = Runtime(profile)
    runtime.run()
    return runtime, start


def heading_errors_deg(folder: Path, overrides: list[str]) -> tuple[np.ndarray, dict]:
    runtime, _ = table2_start(folder, overrides, 4.0)
    sim = runtime.instances["sim"].sim
    slam = runtime.slam
    errors = [math.degrees(math.remainder(p.pose.yaw - sim.state_at(p.header.stamp).yaw, math.tau))
              for p in slam.trajectory()]
    return np.abs(np.array(errors)), slam.metrics()


def along_track_shortfall(folder: Path, overrides: list[str]) -> tuple[float, float]:
    """(true - SLAM distance along the trench, true distance) after 50 s of the mission, m."""
    runtime, start = table2_start(folder, overrides, 50.0)
    sim = runtime.instances["sim"].sim  # keeps the last seconds only: the first pose is the start
    poses = runtime.slam.trajectory()
    true = sim.state_at(poses[-1].header.stamp).x - start[0]
    return true - (poses[-1].pose.x - poses[0].pose.x), true


def test_lidar_only_registration_keeps_the_distance(tmp_path: Path) -> None:
    shortfall, true = along_track_shortfall(tmp_path, ["slam.params.registration_sources=lidar"])
    assert true > 8.0
    assert abs(shortfall) < 0.008 * true, f"SLAM {shortfall:.3f} m short over {true:.2f} m"


NEAREST_PIXEL = ["perception.pseudo-laser.params.slot_sampling=nearest", "perception.pseudo-laser.params.gate_sigmas=0"]


def test_registered_depth_returns_from_the_nearest_pixel_shorten_the_distance(tmp_path: Path) -> None:
    # the check above can fail: the nearest noisy pixel per slot draws far bracket arms short, so
    # the arms seem to move with the robot and pull the registration back (1.2 % when measured)
    shortfall, true = along_track_shortfall(tmp_path, NEAREST_PIXEL)
    assert shortfall > 0.008 * true, f"SLAM {shortfall:.3f} m short over {true:.2f} m"


def test_registered_depth_returns_sampled_on_the_slot_ray_keep_the_distance_closer(tmp_path: Path) -> None:
    # the pseudo-laser's defaults (slot ray, nearest-surface gate): 0.6 % short when measured
    shortfall, true = along_track_shortfall(tmp_path, [])
    assert true > 8.0
    assert abs(shortfall) < 0.008 * true, f"SLAM {shortfall:.3f} m short over {true:.2f} m"


def test_lidar_only_registration_does_not_rotate_the_map(tmp_path: Path) -> None:
    errors, metrics = heading_errors_deg(tmp_path, ["slam.params.registration_sources=lidar"])
    assert len(errors) >= 35
    assert metrics["source_keyframes"] == 0  # the depth returns are mapped, never registered
    assert errors.max() < 0.4, f"heading error up to {errors.max():.2f} deg"


def test_a_source_that_starts_late_does_not_rotate_the_map(tmp_path: Path) -> None:
    errors, metrics = heading_errors_deg(tmp_path, [])  # registration_sources: all (the default)
    assert len(errors) >= 35
    assert metrics["source_keyframes"] >= 1  # the depth camera did start after the first keyframe
    assert errors.max() < 0.4, f"heading error up to {errors.max():.2f} deg"


def test_registering_the_new_source_at_once_is_what_rotated_it(tmp_path: Path) -> None:
    # the check above can fail: with the mechanism off, the same start rotates the map
    errors, metrics = heading_errors_deg(tmp_path, ["slam.params.registration_sources=all",
                                                  "slam.params.new_source_beams=100000"])
    assert metrics["source_keyframes"] == 0
    assert errors.max() > 0.8
