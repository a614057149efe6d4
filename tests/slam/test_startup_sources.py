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


def test_registered_depth_returns_keep_the_distance(tmp_path: Path) -> None:
    # keyframe normals fitted per source (the default): 0.72 % short when measured, with bench-nav's
    # slip scale from two samples (0.29 % long without it: the slip's 2.1 % then goes uncorrected)
    shortfall, true = along_track_shortfall(tmp_path, [])
    assert true > 8.0
    assert abs(shortfall) < 0.009 * true, f"SLAM {shortfall:.3f} m short over {true:.2f} m"


def test_normals_across_the_camera_field_of_view_edge_shorten_the_distance(tmp_path: Path) -> None:
    # the check above can fail: where the camera's view ends, the fused scan steps from the trays to
    # the wall; normals fitted across that robot-fixed step pull each scan back towards its keyframe
    # (1.71 % short when measured)
    shortfall, true = along_track_shortfall(tmp_path, ["slam.params.normals_per_source=false"])
    assert shortfall > 0.012 * true, f"SLAM {shortfall:.3f} m short over {true:.2f} m"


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


def test_keyframe_normals_are_fitted_within_each_source() -> None:
    # The fused scan's step where the camera's view ends (depth: trays 0.42 m off the centre line,
    # beyond it the LIDAR's wall 0.47 m off) is no surface edge: fitted per source, the normals near
    # it stay square to the walls; fitted across it, they tilt along the trench.
    from trenchbot.core.messages import ScanSource
    from trenchbot.plugins.slam.engine import EngineConfig, GraphSlamEngine

    from .synthetic import make_scan

    ranges = np.full(720, np.nan)
    sources = np.full(720, ScanSource.NONE.value, dtype=np.uint8)
    scan = make_scan(0.0, ranges)
    bearing = scan.angles
    seen = (bearing > math.radians(10)) & (bearing < math.radians(60))
    depth = seen & (bearing < math.radians(27))
    ranges[depth] = 0.42 / np.sin(bearing[depth])
    ranges[seen & ~depth] = 0.47 / np.sin(bearing[seen & ~depth])
    sources[depth] = ScanSource.DEPTH.value
    sources[seen & ~depth] = ScanSource.LIDAR.value
    scan = make_scan(0.0, ranges)
    tilt = {}
    for per_source in (True, False):
        engine = GraphSlamEngine(EngineConfig(normals_per_source=per_source))
        pts, normals = engine._keyframe_geometry(scan, engine._points(scan), sources, None)
        near_step = (pts[:, 0] > 0.7) & (pts[:, 0] < 1.05)
        tilt[per_source] = np.abs(normals[near_step, 0]).max()
    assert tilt[True] < 0.1
    assert tilt[False] > 0.3
