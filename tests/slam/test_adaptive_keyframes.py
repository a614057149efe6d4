"""The adaptive keyframe logic (paper eqs. 10-11): tilt test, ATE_trans, K failures -> degraded."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import ImuSample, LaserScan, Pose2D, WheelOdometry
from trenchbot.plugins.slam.adaptive import AdaptiveSlam, FixedKeyframeSlam
from trenchbot.plugins.slam.kiss_icp_slam import KissIcpSlam

from .synthetic import corridor_segments, drive, make_scan, room_segments


def _feed(slam, messages) -> None:
    for m in messages:
        if isinstance(m, LaserScan):
            slam.add_scan(m)
        elif isinstance(m, ImuSample):
            slam.add_imu(m)
        elif isinstance(m, WheelOdometry):
            slam.add_odometry(m)


def _feed_tracking_degraded(slam, messages) -> list[bool]:
    """Feed ``messages``; returns ``slam.degraded()`` after each scan."""
    seen = []
    for m in messages:
        _feed(slam, [m])
        if isinstance(m, LaserScan):
            seen.append(slam.degraded())
    return seen


def _make(cls, **params):
    slam = cls(params, context=RuntimeContext())
    slam.setup()
    return slam


def _path(n: int = 60, step: float = 0.05) -> list[Pose2D]:
    return [Pose2D(1.0 + step * k, 0.2 * math.sin(0.05 * k), 0.1 * math.sin(0.04 * k)) for k in range(n)]


def test_keyframes_follow_ate_trans_and_every_scan_gets_a_pose() -> None:
    poses = _path()
    slam = _make(AdaptiveSlam, loop_closure=False)
    _feed(slam, [m for m in drive(poses, room_segments(), odom_scale=1.03) if not isinstance(m, ImuSample)])
    slam.finish()
    traj = slam.trajectory()
    assert len(traj) == len(poses)
    m = slam.metrics()
    travelled = sum(poses[k].distance_to(poses[k + 1]) for k in range(len(poses) - 1))
    # tau = 0.2 m: one keyframe per ~0.2 m of registered motion, plus the first
    assert abs(m["keyframes"] - (1 + travelled / 0.2)) <= 3
    est = np.array([[p.pose.x, p.pose.y] for p in traj])
    truth = np.array([[p.x - poses[0].x, p.y - poses[0].y] for p in poses])
    assert np.abs(est - truth).max() < 0.05  # odometry is 3 % long; registration fixes it
    assert m["failures"] == 0 and not slam.degraded()
    assert "no IMU in the data: the tilt (AAE) test is skipped" in " ".join(m["notes"])


def test_tilted_scans_fail_the_tilt_test_and_k_failures_make_the_engine_degraded() -> None:
    n = 70
    poses = _path(n)
    pitch = [0.0] * n
    for k in range(20, 38):  # 18 tilted scans > K = 10
        pitch[k] = math.radians(9.0)
    slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10, reanchor="level")
    degraded_seen = _feed_tracking_degraded(slam, drive(poses, room_segments(), pitch=pitch))
    m = slam.metrics()
    assert m["tilt_test"] is True
    assert m["tilt_failures"] == 18
    assert m["degraded_spells"] == 1
    assert m["degraded_scans"] == 18 - 10 + 1
    assert degraded_seen[38 - 1] is True and degraded_seen[-1] is False  # re-anchored on the next level scan
    slam.finish()
    assert len(slam.trajectory()) == n


def test_theta_off_and_fixed_keyframes_register_tilted_scans() -> None:
    n = 40
    poses = _path(n)
    pitch = [math.radians(9.0) if 10 <= k < 20 else 0.0 for k in range(n)]
    msgs = drive(poses, room_segments(), pitch=pitch)
    for cls, params in ((AdaptiveSlam, {"theta_deg": None}), (FixedKeyframeSlam, {})):
        slam = _make(cls, loop_closure=False, **params)
        _feed(slam, msgs)
        m = slam.metrics()
        assert m["tilt_failures"] == 0
        assert m["degraded_spells"] == 0


def test_fixed_keyframes_are_spaced_by_odometry_travel() -> None:
    poses = _path(61, step=0.05)  # 3 m
    slam = _make(FixedKeyframeSlam, loop_closure=False, tau_m=0.5)
    _feed(slam, drive(poses, room_segments()))
    assert 6 <= slam.metrics()["keyframes"] <= 8


@pytest.mark.parametrize("cls", [AdaptiveSlam, FixedKeyframeSlam, KissIcpSlam])
def test_each_method_tracks_a_bracketed_corridor_with_an_odometry_prior(cls) -> None:
    poses = [Pose2D(1.0 + 0.05 * k, 0.0, 0.0) for k in range(80)]
    slam = _make(cls)
    _feed(slam, drive(poses, corridor_segments(), odom_scale=1.05))
    traj = slam.trajectory()
    assert len(traj) == len(poses)
    end = traj[-1].pose
    assert abs(end.x - (poses[-1].x - poses[0].x)) < 0.1  # odometry alone would be 0.2 m long
    assert slam.map().data.max() == 100


def test_configs_construct_with_defaults_and_reject_unknown_keys() -> None:
    from trenchbot.core.errors import ConfigError

    for cls in (AdaptiveSlam, FixedKeyframeSlam, KissIcpSlam):
        cls.Config()
        with pytest.raises(ConfigError, match="unknown key"):
            cls({"no_such_param": 1})
    assert AdaptiveSlam.Config().theta_deg == 5.0 and AdaptiveSlam.Config().tau_m == 0.2
    assert AdaptiveSlam.Config().k_failures == 10 and FixedKeyframeSlam.Config().policy == "fixed"


def test_floor_filter_drops_returns_where_a_pitched_scan_plane_meets_the_floor() -> None:
    from trenchbot.core.messages import Attitude, Header
    from trenchbot.plugins.slam.engine import EngineConfig, GraphSlamEngine

    from .synthetic import make_scan

    engine = GraphSlamEngine(EngineConfig(lidar_height=0.16))
    pitch = math.radians(8.0)  # nose down: beams ahead dip into the floor
    engine.add_imu(ImuSample(Header(0.0, "imu"), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), Attitude(0.0, pitch, 0.0)))
    floor_ahead = 0.16 / math.sin(pitch)  # 1.15 m
    ranges = np.full(360, 3.0)
    scan = make_scan(0.0, ranges)
    kept = engine._drop_floor_hits(scan)
    a = scan.angles
    ahead = np.abs(a) < math.radians(30)
    behind = np.abs(a) > math.radians(150)
    assert np.isnan(kept.ranges[ahead]).all()  # 3 m > 0.8 * 1.15 m / cos(a): floor
    assert np.isfinite(kept.ranges[behind]).all()  # beams behind point up
    near = make_scan(0.0, np.full(360, 0.5 * floor_ahead))
    assert np.isfinite(engine._drop_floor_hits(near).ranges).all()  # a wall nearer than the floor stays


def test_a_degraded_spell_re_anchors_on_level_ground_even_after_a_tilted_keyframe() -> None:
    # keyframes are taken at 4 and then 8 deg of pitch (each within theta of the one before);
    # back on level ground every scan is 8 deg from that keyframe: the engine must re-anchor
    # against gravity once degraded instead of failing for the rest of the run
    n = 80
    poses = _path(n)
    pitch = [math.radians(4.0) if 10 <= k < 20 else math.radians(8.0) if 20 <= k < 30 else 0.0 for k in range(n)]
    slam = _make(AdaptiveSlam, loop_closure=False, theta_deg=5.0, k_failures=10, reanchor="level")
    degraded_seen = _feed_tracking_degraded(slam, drive(poses, room_segments(), pitch=pitch))
    m = slam.metrics()
    assert m["degraded_spells"] == 1
    assert m["tilt_failures"] == 10  # K failures, then the first level scan re-anchors
    assert degraded_seen[30 + 9] is True and not any(degraded_seen[30 + 11:])


def test_along_a_featureless_corridor_the_pose_follows_odometry_not_a_robot_fixed_return() -> None:
    # walls only, no end wall in range, and a return that moves with the robot (what a scan plane
    # meeting the floor 4 m ahead looks like): the matcher would pin every scan to its keyframe
    poses = [Pose2D(15.0 + 0.05 * k, 0.0, 0.0) for k in range(100)]
    msgs = drive(poses, corridor_segments(length=40.0, brackets=False))
    for m in msgs:
        if isinstance(m, LaserScan):
            ahead = np.abs(m.angles) < math.radians(4.0)
            m.ranges[ahead] = (4.0 / np.cos(m.angles[ahead])).astype(np.float32)
    ends = {}
    for ratio in (0.05, 0.0):
        slam = _make(AdaptiveSlam, loop_closure=False, degeneracy_ratio=ratio, axial_ratio=0.0)  # the weak-axis limit off too
        _feed(slam, msgs)
        ends[ratio] = (slam.trajectory()[-1].pose.x, slam.metrics()["degenerate_scans"])
    travelled = poses[-1].x - poses[0].x
    assert abs(ends[0.05][0] - travelled) < 0.05 and ends[0.05][1] > 50
    assert ends[0.0][0] < travelled - 1.0  # without the degeneracy test the pose sticks


def test_a_person_walking_down_the_trench_does_not_drag_the_pose() -> None:
    # walls only (the axis is degenerate), and a 0.3 m square walking towards the robot along the
    # centre line: its front face is the only thing in the scan with information along the axis,
    # and it moves; where the keyframes' rays passed freely its returns are dynamic
    from .synthetic import cast, make_scan

    poses = [Pose2D(15.0 + 0.05 * k, 0.0, 0.0) for k in range(100)]
    walls = corridor_segments(length=40.0, brackets=False)
    msgs = drive(poses, walls)
    scans = [m for m in msgs if isinstance(m, LaserScan)]
    rng = np.random.default_rng(1)
    for k, scan in enumerate(scans):
        if k < 30:
            continue  # the person walks in once the robot has seen the trench empty
        x = 22.0 - 0.03 * (k - 30)
        person = np.array([(x, -0.15, x, 0.15), (x, 0.15, x + 0.3, 0.15), (x + 0.3, 0.15, x + 0.3, -0.15),
                           (x + 0.3, -0.15, x, -0.15)])
        ranges = cast(poses[k], np.vstack((walls, person))) + rng.normal(0.0, 0.005, 360)
        scan.ranges[:] = make_scan(scan.header.stamp, ranges).ranges
    travelled = poses[-1].x - poses[0].x
    ends = {}
    for logodds in (-2.0, None):
        slam = _make(AdaptiveSlam, loop_closure=False, dynamic_free_logodds=logodds, axial_ratio=0.0)
        _feed(slam, msgs)
        ends[logodds] = (slam.trajectory()[-1].pose.x, slam.metrics()["dynamic_returns"])
    x, dynamic = ends[-2.0]
    assert abs(x - travelled) < 0.05 and dynamic > 500
    assert abs(ends[None][0] - travelled) > 0.2  # registered, the person drags the pose


@pytest.mark.parametrize("cls", [AdaptiveSlam, FixedKeyframeSlam, KissIcpSlam])
def test_slam_registers_a_fused_scans_registration_fusion(cls, monkeypatch) -> None:
    # FusedScan.registration (the depth camera's ray-sampled, gated ranges) is what SLAM registers;
    # the obstacle fusion beside it (nearest pixels) is for obstacle avoidance only
    from trenchbot.core.messages import FusedScan, ScanSource

    ranges = np.full(360, 2.0, dtype=np.float32)
    main = make_scan(0.1, ranges)
    sharp = make_scan(0.1, ranges + 0.01)
    source = np.full(360, ScanSource.LIDAR.value, dtype=np.uint8)
    slam = _make(cls)
    seen = []
    if cls is KissIcpSlam:
        from trenchbot.plugins.slam import kiss_icp_slam

        inner, method = kiss_icp_slam, "scan_points"
    else:
        inner, method = slam.engine, "add_scan"
    original = getattr(inner, method)

    def watch(laser, *args, **kwargs):
        seen.append(laser)
        return original(laser, *args, **kwargs)

    monkeypatch.setattr(inner, method, watch)
    slam.add_scan(FusedScan(main, source, registration=FusedScan(sharp, source.copy())))
    assert seen and seen[0] is sharp
    slam.add_scan(FusedScan(make_scan(0.2, ranges), source))
    assert seen[-1] is not sharp and seen[-1].header.stamp == pytest.approx(0.2)


def test_the_map_asked_for_after_every_scan_is_the_map_rebuilt_from_every_keyframe() -> None:
    # between optimisations the map is extended with the new keyframes, not rebuilt (the closed loop asks
    # for it every cycle); after one it is rebuilt, since the keyframes moved
    slam = _make(AdaptiveSlam, loop_closure=False)
    engine = slam.engine
    compared = 0
    for m in drive(_path(80), room_segments(), odom_scale=1.03):
        _feed(slam, [m])
        if not isinstance(m, LaserScan) or not engine.keyframes:
            continue
        served = engine.build_map()
        engine._map_cache = None
        rebuilt = engine.build_map()
        assert np.array_equal(served.origin_cell, rebuilt.origin_cell)
        assert np.array_equal(served.logodds, rebuilt.logodds)
        compared += 1
    assert compared >= 60 and len(engine.keyframes) >= 5
    served.logodds[:] = 0.0  # the caller's copy: the engine's grid is not touched
    assert np.array_equal(engine.build_map().logodds, rebuilt.logodds)
    before = engine.graph.poses.copy()
    engine.graph.poses[1:, 1] += 0.1  # an optimisation that moved every keyframe but the first
    engine.stats.optimizations += 1
    moved = engine.build_map()
    engine._map_cache = None
    assert np.array_equal(moved.logodds, engine.build_map().logodds)
    assert not np.array_equal(moved.logodds, rebuilt.logodds)
    engine.graph.poses[:] = before
