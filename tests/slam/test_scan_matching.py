"""Registration building blocks: ICP, correlative search, pose graph (scipy and gtsam agree)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from trenchbot.core.messages import Pose2D
from trenchbot.plugins.slam.geometry import between, compose, transform_points
from trenchbot.plugins.slam.pose_graph import Factor, PoseGraph, information_from_sigmas
from trenchbot.plugins.slam.scan_matching import (
    LikelihoodField,
    PointSubmap,
    correlative_search,
    icp_point_to_line,
    scan_points,
)

from .synthetic import cast, corridor_segments, make_scan, room_segments


def _points(pose: Pose2D, segments: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return scan_points(make_scan(0.0, cast(pose, segments) + rng.normal(0, 0.003, 360)))


def test_icp_recovers_a_known_motion_in_a_room() -> None:
    segs = room_segments()
    ref = _points(Pose2D(3.0, 0.0, 0.0), segs, 1)
    submap = PointSubmap(transform_points([3.0, 0.0, 0.0], ref))
    true = np.array([3.25, 0.1, math.radians(6.0)])
    src = _points(Pose2D(*true), segs, 2)
    result = icp_point_to_line(src, submap, [3.0, 0.0, 0.0], max_distance=0.6, min_distance=0.15)
    assert result.inlier_fraction > 0.9
    assert np.hypot(*(result.pose[:2] - true[:2])) < 0.01
    assert abs(result.pose[2] - true[2]) < math.radians(0.2)


def test_icp_information_is_degenerate_along_a_plain_corridor() -> None:
    segs = corridor_segments(60.0, brackets=False)
    pts = _points(Pose2D(20.0, 0.0, 0.0), segs)
    submap = PointSubmap(transform_points([20.0, 0.0, 0.0], pts))
    result = icp_point_to_line(pts, submap, [20.0, 0.0, 0.0])
    eig = np.linalg.eigvalsh(result.information[:2, :2])
    assert eig[0] < 0.05 * eig[1]  # nothing pins x along the walls


def test_correlative_search_finds_a_large_offset_that_icp_alone_misses() -> None:
    segs = room_segments()
    ref = _points(Pose2D(3.0, 0.0, 0.0), segs, 1)
    world = transform_points([3.0, 0.0, 0.0], ref)
    field = LikelihoodField(world, resolution=0.05, sigma=0.1)
    true = np.array([3.0, 0.0, 0.0])
    guess = np.array([3.45, -0.35, math.radians(9.0)])
    score, found = correlative_search(field, ref, guess, window_xy=0.6, window_yaw=math.radians(12),
                                      step_xy=0.05, step_yaw=math.radians(1.0))
    assert score > 0.5
    refined = icp_point_to_line(ref, PointSubmap(world), found)
    assert np.hypot(*(refined.pose[:2] - true[:2])) < 0.02
    assert abs(refined.pose[2]) < math.radians(0.5)


def _square_graph(rng: np.random.Generator) -> tuple[PoseGraph, np.ndarray]:
    true = [np.zeros(3)]
    for k in range(40):
        true.append(compose(true[-1], [1.0, 0.0, math.pi / 2 if k % 10 == 9 else 0.0]))
    truth = np.array(true)
    graph = PoseGraph()
    est = [truth[0]]
    zs = [between(truth[k - 1], truth[k]) + rng.normal(0, [0.02, 0.02, 0.01]) for k in range(1, 41)]
    for z in zs:
        est.append(compose(est[-1], z))
    for p in est:
        graph.add_node(p)
    for k, z in enumerate(zs):
        graph.add_factor(Factor(k, k + 1, z, information_from_sigmas(0.02, 0.02, 0.01)))
    return graph, truth


@pytest.mark.parametrize("backend", ["scipy", "gtsam"])
def test_loop_closure_pulls_the_chain_back_and_a_robust_kernel_ignores_an_outlier(backend: str) -> None:
    if backend == "gtsam":
        pytest.importorskip("gtsam")
    graph, truth = _square_graph(np.random.default_rng(3))
    drift = np.abs(graph.poses[:, :2] - truth[:, :2]).max()
    graph.add_factor(Factor(0, 40, between(truth[0], truth[40]), information_from_sigmas(0.01, 0.01, 0.005),
                            "loop", "cauchy", 3.0))
    graph.add_factor(Factor(5, 25, np.array([3.0, 1.0, 0.5]), information_from_sigmas(0.01, 0.01, 0.005),
                            "loop", "cauchy", 3.0))
    graph.optimize(backend=backend, iterations=50)
    err = np.abs(graph.poses[:, :2] - truth[:, :2]).max()
    assert drift > 0.3
    assert err < 0.5 * drift


def test_scipy_and_gtsam_backends_agree() -> None:
    pytest.importorskip("gtsam")
    graph, truth = _square_graph(np.random.default_rng(4))
    graph.add_factor(Factor(0, 40, between(truth[0], truth[40]), information_from_sigmas(0.01, 0.01, 0.005)))
    other = copy.deepcopy(graph)
    graph.optimize(backend="scipy", iterations=50)
    other.optimize(backend="gtsam", iterations=50)
    assert np.abs(graph.poses - other.poses).max() < 1e-3


def test_pose_graph_rejects_a_factor_to_a_missing_node() -> None:
    from trenchbot.core.errors import SlamError

    graph = PoseGraph()
    graph.add_node([0, 0, 0])
    with pytest.raises(SlamError, match="between nodes 0 and 3"):
        graph.add_factor(Factor(0, 3, np.zeros(3), np.eye(3)))
