"""What the SLAM does with the wheels along a trench, where the scans say little about the axis.

- the odometry is projected onto the map plane with the IMU pitch (a ramp's length is not its map length);
- the odometry's scale (track slip) is learnt where something pins the axis, and carries the pose beyond;
- a pull along the weak axis (a scan plane meeting a ramp moves with the robot) is limited per scan;
- a degraded spell that drives out of the submap starts a new one instead of failing for good.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.messages import ImuSample, LaserScan, Pose2D, WheelOdometry
from trenchbot.plugins.slam.adaptive import AdaptiveSlam
from trenchbot.plugins.slam.engine import EngineConfig, GraphSlamEngine

from .synthetic import cast, corridor_segments, drive, make_scan, room_segments
from .test_adaptive_keyframes import _feed, _make


def _straight(x0: float, x1: float, step: float = 0.05) -> list[Pose2D]:
    return [Pose2D(x, 0.0, 0.0) for x in np.arange(x0, x1 + 1e-9, step)]


def test_on_a_ramp_the_odometry_is_projected_onto_the_map_plane() -> None:
    poses = _straight(1.0, 5.0)
    pitch = [math.radians(12.0)] * len(poses)
    # the tracks measure the ramp's length: 1 / cos(12 deg) = 2.2 % more than the map's
    msgs = drive(poses, room_segments(), pitch=pitch, odom_scale=1.0 / math.cos(math.radians(12.0)))
    ends = {}
    for project in (True, False):
        slam = _make(AdaptiveSlam, loop_closure=False, project_odometry=project, odometry_scale=False)
        for m in msgs:
            if isinstance(m, (ImuSample, WheelOdometry)):
                _feed(slam, [m])
        ends[project] = slam.engine.odometry_at(msgs[-1].header.stamp)[0]
    travelled = poses[-1].x - poses[0].x
    assert abs(ends[True] - travelled) < 0.002 * travelled
    assert ends[False] > travelled * 1.02


def _end_wall_then_nothing(odom_scale: float, **params) -> tuple[float, dict]:
    # from 0.5 m to 9 m the wall behind (x = -1) is in range and pins the axis; then 13 m more
    # with only the side walls (the LIDAR reaches 12 m, the far end is 40 m away)
    poses = _straight(0.5, 22.0)
    msgs = drive(poses, corridor_segments(length=40.0, brackets=False), odom_scale=odom_scale)
    slam = _make(AdaptiveSlam, loop_closure=False, **params)
    _feed(slam, msgs)
    slam.finish()
    return slam.trajectory()[-1].pose.x - (poses[-1].x - poses[0].x), slam.metrics()


@pytest.mark.parametrize("estimator", ["anchored-runs", "samples"])
def test_the_odometry_scale_is_learnt_where_an_end_wall_pins_the_axis(estimator: str) -> None:
    # the tracks slip: the odometry reads 4 % long. This 1-degree scanner puts half the simulated
    # RPLIDAR's beams on the wall (a quarter of the information at half the distance), and the
    # wall pins the axis for the first 2.5 m only: lower anchor threshold, shorter baseline
    error, metrics = _end_wall_then_nothing(1.04, scale_anchor_info=5.0e3, scale_baseline_m=0.5,
                                            scale_estimator=estimator)
    if estimator == "samples":
        assert metrics["odometry_scale_samples"] >= 3
    else:  # one run, from the start until the wall leaves the scanner's reach
        assert metrics["odometry_scale_samples"] >= 1
        assert metrics["odometry_scale_travel_m"] > 2.0
    assert abs(metrics["odometry_scale"] - 1 / 1.04) < 0.01
    assert abs(error) < 0.15, f"final pose {error:+.3f} m off"
    # the check can fail: without the estimate the 13 m beyond the wall's reach come out 4 % long
    error_off, metrics_off = _end_wall_then_nothing(1.04, scale_anchor_info=5.0e3, scale_baseline_m=0.5,
                                                     scale_estimator=estimator, odometry_scale=False)
    assert metrics_off["odometry_scale"] == 1.0
    assert error_off > 0.4


def test_the_anchored_runs_scale_is_length_weighted_over_the_most_recent_window() -> None:
    engine = GraphSlamEngine(EngineConfig(scale_estimator="anchored-runs", scale_window_m=4.0, scale_min_travel_m=1.0))
    engine._scale_runs = [(0.45, 0.5)]  # 0.5 m of anchored travel: not enough to apply
    engine._update_scale()
    assert engine._odom_scale == 1.0
    engine._scale_runs.append((1.96, 2.0))  # the ratio of the sums, not the mean of the ratios
    engine._update_scale()
    assert engine._odom_scale == pytest.approx(2.41 / 2.5)
    # runs beyond the 4 m window are dropped: the slip of the floor the robot is on now
    engine._scale_runs += [(0.99, 1.0)] * 4
    engine._update_scale()
    assert engine._odom_scale == pytest.approx(0.99)


def test_a_pull_along_the_axis_is_limited_per_scan() -> None:
    # side walls only and a line across the trench 1.2 m ahead that moves with the robot: where a
    # level scan plane meets a ramp while the robot pitches. It pins every scan to its keyframe.
    poses = _straight(15.0, 19.95)
    walls = corridor_segments(length=40.0, brackets=False)
    msgs = drive(poses, walls)
    rng = np.random.default_rng(3)
    scans = [m for m in msgs if isinstance(m, LaserScan)]
    for pose, scan in zip(poses, scans, strict=True):
        ramp = np.array([(pose.x + 1.2, -0.6, pose.x + 1.2, 0.6)])
        scan.ranges[:] = make_scan(scan.header.stamp, cast(pose, np.vstack((walls, ramp))) + rng.normal(0, 0.005, 360)).ranges
    travelled = poses[-1].x - poses[0].x
    ends = {}
    for ratio in (0.5, 0.0):
        slam = _make(AdaptiveSlam, loop_closure=False, axial_ratio=ratio, odometry_scale=False)
        _feed(slam, msgs)
        ends[ratio] = (slam.trajectory()[-1].pose.x, slam.metrics()["axial_limited"])
    assert ends[0.5][1] > 50
    assert ends[0.5][0] > 0.85 * travelled
    assert ends[0.0][0] < 0.5 * travelled  # without the limit the pose sticks to the moving line


def test_a_degraded_spell_that_leaves_the_submap_starts_a_new_one() -> None:
    # 20 level scans in the room, 15 tilted ones (K = 10: degraded), then the scans show another
    # place altogether (the robot came down a long ramp into a new bay): nothing matches the submap
    n = 60
    poses = [Pose2D(1.0 + 0.05 * k, 0.0, 0.0) for k in range(n)]
    pitch = [math.radians(9.0) if 20 <= k < 35 else 0.0 for k in range(n)]
    msgs = drive(poses, room_segments(), pitch=pitch)
    bay = corridor_segments(length=40.0, width=2.0, brackets=True) + np.array([-5.0, 0.3, -5.0, 0.3])
    rng = np.random.default_rng(4)
    scans = [m for m in msgs if isinstance(m, LaserScan)]
    for k in range(35, n):
        scans[k].ranges[:] = make_scan(scans[k].header.stamp, cast(poses[k], bay) + rng.normal(0, 0.005, 360)).ranges
    slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10, reanchor="level")
    _feed(slam, msgs)
    m = slam.metrics()
    assert m["degraded_spells"] == 1 and m["submap_restarts"] == 1
    assert not slam.degraded()
    # 0.75 m unregistered in the spell; the restart waits for restart_travel_m (1 m) of it
    statuses = [r.status for r in slam.engine.scans]
    restart = statuses.index("keyframe", 35)
    assert set(statuses[35:restart]) == {"failed"} and 5 <= restart - 35 <= 6
    assert set(statuses[restart + 1:]) <= {"registered", "keyframe"}
    # and the pose carried on through the spell and the restart (not reset)
    assert abs(slam.trajectory()[-1].pose.x - (poses[-1].x - poses[0].x)) < 0.1


def test_a_short_occlusion_in_a_degraded_spell_is_no_restart() -> None:
    # the same spell, but the robot creeps (1 cm per scan) and the foreign scans last 8 scans: it
    # has not left its submap, so no keyframe may be made from what occluded the view
    n = 60
    poses = [Pose2D(1.0 + 0.01 * k, 0.0, 0.0) for k in range(n)]
    pitch = [math.radians(9.0) if 20 <= k < 35 else 0.0 for k in range(n)]
    msgs = drive(poses, room_segments(), pitch=pitch)
    clutter = corridor_segments(length=3.0, width=0.8, brackets=True) + np.array([0.5, 0.0, 0.5, 0.0])
    rng = np.random.default_rng(5)
    scans = [m for m in msgs if isinstance(m, LaserScan)]
    for k in range(45, 53):  # the first level scans after the spell (the attitude lags the pitch)
        scans[k].ranges[:] = make_scan(scans[k].header.stamp, cast(poses[k], clutter) + rng.normal(0, 0.005, 360)).ranges
    slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10, reanchor="level")
    _feed(slam, msgs)
    m = slam.metrics()
    assert m["degraded_spells"] == 1 and m["submap_restarts"] == 0
    assert not slam.degraded()  # re-anchored on the room once the view was clear


def test_on_a_steady_slope_a_degraded_spell_re_anchors_without_waiting_for_level_ground() -> None:
    # a long 9 deg ramp: the first K scans on it fail the tilt test (the keyframe is level), the
    # engine is degraded, and once the attitude has been steady for steady_scans it registers again
    n = 70
    poses = [Pose2D(1.0 + 0.05 * k, 0.0, 0.0) for k in range(n)]
    pitch = [math.radians(9.0) if k >= 20 else 0.0 for k in range(n)]
    msgs = drive(poses, room_segments(), pitch=pitch)
    for reanchor, failures in (("steady", 10), ("level", 50)):
        slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10, reanchor=reanchor)
        _feed(slam, msgs)
        m = slam.metrics()
        assert m["degraded_spells"] == 1
        assert m["tilt_failures"] == failures, reanchor
        assert slam.degraded() is (reanchor == "level")


def test_a_robot_that_stops_on_a_ramp_re_anchors_once() -> None:
    # the steady re-anchor makes a keyframe, so the slope becomes the tilt test's reference; without
    # it the next scan is tested against the level keyframe again and the spells repeat
    n = 70
    poses = [Pose2D(1.0 + 0.05 * min(k, 22), 0.0, 0.0) for k in range(n)]  # stops 2 scans onto the ramp
    pitch = [math.radians(9.0) if k >= 20 else 0.0 for k in range(n)]
    slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10)
    _feed(slam, drive(poses, room_segments(), pitch=pitch))
    m = slam.metrics()
    assert m["degraded_spells"] == 1 and m["tilt_failures"] == 10
    assert not slam.degraded()
