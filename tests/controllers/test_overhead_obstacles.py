"""Obstacles only the depth camera sees (a cable hanging across the channel, a low box, a bracket arm):
held until the camera sees them free, stopped before with the guard's margin, reported as blocking.

The closed-loop cases generate their worlds here (sim world YAML in ``tmp_path``), with the cable
between the LIDAR plane (0.16 m) and the robot's top (0.35 m) at heights and distances that no
shipped world uses, and above the top (driven under)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import CameraIntrinsics, DepthImage, Header, LaserScan, Pose2D, VelocityCommand
from trenchbot.core.profile import load_profile
from trenchbot.core.registry import PluginRegistry
from trenchbot.core.runtime import Runtime
from trenchbot.plugins.controllers.limits import MotionLimits
from trenchbot.plugins.controllers.obstacle_layer import ObstacleLayer
from trenchbot.plugins.controllers.safety import SafetyGuard
from trenchbot.plugins.perception.pseudo_laser_geometric import PseudoLaserGeometric

N = 720
ANGLES = -math.pi + np.arange(N) * 2 * math.pi / N
CAMERA = (0.22, 0.0)


def _scan(t: float, ranges: np.ndarray) -> LaserScan:
    return LaserScan(Header(t, "base_link"), -math.pi, ANGLES[-1], 2 * math.pi / N, 0.0, 0.1, 0.0, 12.0,
                     ranges.astype(np.float32))


def _cells_near(layer: ObstacleLayer, x: float, y: float = 0.0, r: float = 0.06) -> int:
    pts = layer.occupied_points()
    if len(pts) == 0:
        return 0
    return int(np.sum((np.abs(pts[:, 0] - x) < r) & (np.abs(pts[:, 1] - y) < r)))


# ----------------------------------------------------------------------------- the layer


@pytest.mark.parametrize("cable_x", [0.70, 0.78])
def test_a_held_return_inside_the_camera_blind_range_is_not_cleared_by_the_cameras_rays(cable_x: float) -> None:
    """The camera saw a cable ahead, then (too near to see it) sees a bracket farther on the same bearing:
    that ray passed the cable inside the camera's 0.6 m blind range and says nothing about it."""
    ahead = np.abs(ANGLES) < math.radians(1.0)
    cable = np.full(N, np.nan)
    cable[ahead] = cable_x + 0.6  # first seen from 0.6 m farther back
    layer = ObstacleLayer()
    blind = ObstacleLayer()  # the same, without a blind range: what the layer did before
    for lay, blind_m in ((layer, 0.6), (blind, 0.0)):
        for k in range(2):
            lay.update(Pose2D(-0.6, 0.0, 0.0), _scan(0.1 * k, np.where(ahead, cable, 3.0)), held=ahead,
                       held_origin=CAMERA, held_blind=blind_m)
        assert _cells_near(lay, cable_x) > 0
        far = np.where(ahead, 2.0, 3.0)  # the camera's return on the cable's bearing is now 2 m off
        for k in range(5):
            lay.update(Pose2D(), _scan(0.5 + 0.1 * k, far), held=ahead, held_origin=CAMERA, held_blind=blind_m)
    assert _cells_near(layer, cable_x) > 0
    assert _cells_near(blind, cable_x) == 0


def test_a_held_cell_stays_until_the_camera_sees_it_free() -> None:
    ahead = np.abs(ANGLES) < math.radians(1.5)
    seen = np.where(ahead, 1.5, 3.0)
    layer = ObstacleLayer()  # hold_s: until seen free
    for k in range(2):
        layer.update(Pose2D(), _scan(0.1 * k, seen), held=ahead, held_origin=CAMERA, held_blind=0.6)
    assert _cells_near(layer, 1.5) > 0
    for k in range(300):  # a minute of LIDAR beams passing under it, and the camera seeing nothing there
        layer.update(Pose2D(), _scan(0.3 + 0.2 * k, np.full(N, 3.0)), held=np.zeros(N, dtype=bool))
    assert _cells_near(layer, 1.5) > 0
    # the camera sees past it (its own range 2.5 m; the fused slot is the LIDAR's): free
    camera = np.where(ahead, 2.5, np.nan)
    for k in range(3):
        layer.update(Pose2D(), _scan(70.0 + 0.1 * k, np.full(N, 3.0)), held=np.zeros(N, dtype=bool),
                     held_origin=CAMERA, held_blind=0.6, see_through=camera)
    assert _cells_near(layer, 1.5) == 0
    with pytest.raises(Exception, match="see_through"):
        layer.update(Pose2D(), _scan(80.0, np.full(N, 3.0)), held=np.zeros(N, dtype=bool), held_origin=CAMERA,
                     see_through=np.zeros(5))


def test_a_finite_hold_still_expires() -> None:
    ahead = np.abs(ANGLES) < math.radians(1.5)
    layer = ObstacleLayer(hold_s=2.0)
    layer.update(Pose2D(), _scan(0.0, np.where(ahead, 1.2, 3.0)), held=ahead)
    layer.update(Pose2D(), _scan(1.0, np.full(N, 3.0)), held=np.zeros(N, dtype=bool))
    assert _cells_near(layer, 1.2) > 0
    for k in range(3):
        layer.update(Pose2D(), _scan(3.0 + 0.1 * k, np.full(N, 3.0)), held=np.zeros(N, dtype=bool))
    assert _cells_near(layer, 1.2) == 0


def test_cells_under_the_body_are_forgotten() -> None:
    ahead = np.abs(ANGLES) < math.radians(3.0)
    layer = ObstacleLayer()
    layer.update(Pose2D(), _scan(0.0, np.where(ahead, 1.0, 3.0)), held=ahead)
    assert _cells_near(layer, 1.0) > 0
    layer.clear_footprint(Pose2D(0.4, 0.0, 0.0), 0.25, 0.15)  # the front at 0.65: short of the cells
    assert _cells_near(layer, 1.0) > 0
    layer.clear_footprint(Pose2D(0.9, 0.0, 0.3), 0.25, 0.15)  # the body over them: they cannot be there
    assert _cells_near(layer, 1.0) == 0
    assert not np.isfinite(layer.held_hit).any()


# ----------------------------------------------------------------------------- the camera's blind range


@pytest.mark.parametrize(("vfov", "range_min", "expected"), [(49.5, 0.6, 0.6), (49.5, 0.3, 0.35), (20.0, 0.6, 0.91)])
def test_the_blind_range_is_the_minimum_depth_or_where_the_field_of_view_spans_the_band(
    vfov: float, range_min: float, expected: float
) -> None:
    stage = PseudoLaserGeometric({}, context=RuntimeContext())
    stage.setup()
    k = CameraIntrinsics.from_fov(320, 240, 60.0, vfov)
    image = DepthImage(Header(0.0, "camera_depth"), np.zeros((240, 320), dtype=np.float32), k, range_min, 8.0)
    stage.convert(image)
    # band: max_step 0.09 to top 0.35 + 0.05; camera at 0.25 m: 0.16 m below it, 0.15 m above
    assert stage.blind_range_m == pytest.approx(expected, abs=0.01)


# ----------------------------------------------------------------------------- the guard


def _guard(front: float) -> SafetyGuard:
    limits = MotionLimits(max_linear=0.2, max_angular=0.6, linear_accel=0.5, angular_accel=1.5, track_width=0.25,
                          max_track_speed=0.4, min_linear=0.0)
    return SafetyGuard(length=0.5, width=0.3, limits=limits, margin=0.02, front_margin=front)


def _trigger_gap(guard: SafetyGuard, y: float = 0.0, *, ahead: bool = True) -> float:
    """The largest gap between the robot's front and a point straight ahead (at lateral ``y``) at which
    the guard stops a 0.2 m/s command."""
    cmd = VelocityCommand(0.0, 0.2, 0.0)
    for gap in np.arange(1.0, 0.0, -0.005):
        pt = np.array([[0.25 + gap, y]])
        if guard.imminent_collision(Pose2D(), cmd, pt, ahead=pt if ahead else np.zeros((0, 2))):
            return float(gap)
    return 0.0


@pytest.mark.parametrize("front", [0.15, 0.25])
def test_the_guard_stops_front_margin_before_what_lies_in_the_swept_volume(front: float) -> None:
    guard = _guard(front)
    gap = _trigger_gap(guard)
    assert gap >= front + 0.02  # it stops at least front_margin + margin before the point
    assert gap > _trigger_gap(_guard(0.0)) + front - 0.01
    assert _trigger_gap(guard, y=0.2) == 0.0  # beside the lane: passed
    assert _trigger_gap(guard, ahead=False) == pytest.approx(_trigger_gap(_guard(0.0)), abs=0.006)  # static only
    # backing away from it, or turning on the spot, stays allowed
    pt = np.array([[0.25 + front / 2, 0.0]])
    assert not guard.imminent_collision(Pose2D(), VelocityCommand(0.0, -0.1, 0.0), pt, ahead=pt)
    assert not guard.imminent_collision(Pose2D(), VelocityCommand(0.0, 0.0, 0.5), pt, ahead=pt)


# ----------------------------------------------------------------------------- closed loop


def _world(tmp_path: Path, name: str, **extra: Any) -> str:
    """A straight 10 m channel, 1.2 m wide, brackets on both walls (arms at 0.3 m and above)."""
    world: dict[str, Any] = {
        "name": name, "seed": 5,
        "trench": {"width": 1.2, "depth": 1.5, "sections": [{"type": "straight", "length": 10}]},
        "floor": {"roughness": {"amplitude": 0.002, "correlation": 0.3}},
        "brackets": {"spacing": 1.0, "start": 0.5, "heights": [0.3, 0.6, 0.9, 1.2], "depth": 0.2},
        "start": [1.0, 0.0, 0.0],
        **extra,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(world, sort_keys=False))
    return str(path)


_REGISTRY: PluginRegistry | None = None


def run_nav(world: str, goal: float, out: Path, *sets: str, give_up_fast: bool = False) -> dict[str, Any]:
    """bench-nav on ``world`` to (goal, 0); ``give_up_fast``: shortened waits (a blocked mission gives up
    ~10 s after it stopped)."""
    global _REGISTRY
    _REGISTRY = _REGISTRY or PluginRegistry()
    fast = ["fusion.params.stuck_timeout_s=4", "fusion.params.max_plan_failures=2"] if give_up_fast else []
    overrides = [f"fusion.params.goal=[{goal},0]", *fast, "mission.duration_s=90", *sets]
    prof = load_profile("bench-nav", overrides, registry=_REGISTRY, shortcuts={"world": world})
    summary = Runtime(prof, registry=_REGISTRY, output_dir=out).run()
    assert summary.status in ("completed", "stopped"), summary.error
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def _cable(at: float, height: float) -> dict[str, Any]:
    return {"at": at, "height": height, "sag": 0.1, "diameter": 0.03, "direction": "across"}


def _assert_stopped_before(summary: dict[str, Any], at: float, margin: float = 0.15) -> None:
    nav = summary["navigation"]
    assert summary["collisions"] == 0, summary["ground_truth"]["collision_log"]
    assert summary["min_clearance_m"] >= margin  # ground truth: the body kept that far from the obstacle
    assert nav["success"] is False
    assert nav["failure"].startswith("blocked by an overhead obstacle at ")
    assert abs(nav["blocked_by"]["at_m"] - at) < 0.15
    assert summary["blocked_by"]["message"] == nav["failure"].split(" (")[0]


@pytest.mark.parametrize(("height", "at"), [(0.22, 2.7), pytest.param(0.33, 5.6, marks=pytest.mark.slow),
                                            pytest.param(0.18, 4.0, marks=pytest.mark.slow),
                                            pytest.param(0.27, 5.6, marks=pytest.mark.slow)])
def test_a_cable_between_the_lidar_plane_and_the_top_stops_the_robot_before_it(
    height: float, at: float, tmp_path: Path
) -> None:
    world = _world(tmp_path, f"cable-{height}-{at}", hanging_cables=[_cable(at, height)])
    summary = run_nav(world, 9.0, tmp_path / "run", give_up_fast=True)
    _assert_stopped_before(summary, at - 0.015)


@pytest.mark.slow
def test_a_cable_above_the_robots_top_is_driven_under(tmp_path: Path) -> None:
    world = _world(tmp_path, "cable-high", hanging_cables=[_cable(3.5, 0.45)])
    summary = run_nav(world, 7.0, tmp_path / "run")
    assert summary["collisions"] == 0
    assert summary["navigation"]["success"] is True
    assert summary["navigation"]["blocked_by"] is None


@pytest.mark.slow
@pytest.mark.parametrize(("name", "obstacle", "room"), [
    ("low-box-beside", {"type": "box", "at": 4.0, "offset": 0.35, "size": [0.4, 0.5, 0.13]}, True),
    ("low-box-across", {"type": "box", "at": 4.0, "offset": 0.0, "size": [0.3, 1.2, 0.13]}, False),
    ("arm-beside", {"type": "pipe", "at": 3.6, "offset": -0.4, "length": 0.4, "diameter": 0.04,
                    "elevation": 0.21}, True),
    ("arm-across", {"type": "pipe", "at": 3.6, "offset": 0.0, "length": 1.2, "diameter": 0.04,
                    "elevation": 0.21}, False),
])
def test_obstacles_only_the_camera_sees_are_passed_where_there_is_room(
    name: str, obstacle: dict[str, Any], room: bool, tmp_path: Path
) -> None:
    world = _world(tmp_path, name, obstacles=[obstacle])
    summary = run_nav(world, 7.0, tmp_path / "run", give_up_fast=not room)
    assert summary["collisions"] == 0, summary["ground_truth"]["collision_log"]
    if room:
        assert summary["navigation"]["success"] is True
    else:
        near_face = obstacle["at"] - obstacle.get("size", [obstacle.get("diameter", 0.0)])[0] / 2
        # the guard keeps 0.15 m from the layer's cells; the SLAM pose slides a few cm along the trench
        # against them while DWA creeps up (low box: 0.099 m by the ground truth)
        _assert_stopped_before(summary, near_face, margin=0.08)
