"""Contract suites: every registered plugin, built-in or outside, is checked against its kind.

A plugin that needs peers or parameters to be brought up defines a classmethod
``contract_setup(context) -> dict`` that adds peer instances to ``context.instances`` and returns
the params to use. Hardware devices may raise a ``DeviceError`` when configure/activate cannot
reach the hardware; close() must still work afterwards.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError, PlanningError
from trenchbot.core.kinds import (
    Actuator,
    ControlInput,
    Controller,
    Perception,
    Planner,
    PlanResult,
    Slam,
)
from trenchbot.core.messages import (
    Header,
    LaserScan,
    OccupancyGrid,
    Path,
    Pose2D,
    PoseStamped,
    TrackCommand,
    VelocityCommand,
    WheelOdometry,
    stamp_of,
)
from trenchbot.core.plugin import NAME_PATTERN, LifecycleState, Plugin, PluginConfig, PluginKind
from trenchbot.core.registry import PluginEntry, PluginRegistry

REGISTRY = PluginRegistry()


def entries(kind: PluginKind | None = None) -> list[PluginEntry]:
    return REGISTRY.entries(kind)


def ids(entry: PluginEntry) -> str:
    return f"{entry.kind.value}:{entry.name}"


def build(entry: PluginEntry, seed: int = 0) -> tuple[Plugin, RuntimeContext]:
    context = RuntimeContext(seed=seed)
    setup = getattr(entry.cls, "contract_setup", None)
    params: dict[str, Any] = setup(context) if callable(setup) else {}
    plugin = entry.cls(params, context=context, instance_id="subject")
    context.instances["subject"] = plugin
    return plugin, context


def bring_up(plugin: Plugin) -> bool:
    """configure + activate; False when a device reports missing hardware (allowed)."""
    for peer in plugin.context.instances.values():
        if peer is not plugin and peer.state is LifecycleState.CREATED:
            peer.configure()
            peer.activate()
    try:
        plugin.configure()
        plugin.activate()
    except DeviceError:
        if plugin.kind is not PluginKind.DEVICE:
            raise
        plugin.close()
        assert plugin.state is LifecycleState.CLOSED
        return False
    return True


def close_all(plugin: Plugin) -> None:
    plugin.close()
    for peer in plugin.context.instances.values():
        peer.close()


def test_there_are_plugins_of_every_kind_used_by_the_bench():
    for kind in (PluginKind.DEVICE, PluginKind.SLAM):
        assert entries(kind), f"no {kind} plugin registered"
    assert not [p for p in REGISTRY.problems if p.distribution == "trenchbot"], REGISTRY.problems


@pytest.mark.parametrize("entry", entries(), ids=ids)
def test_every_plugin_is_well_formed(entry: PluginEntry):
    cls = entry.cls
    assert NAME_PATTERN.match(cls.name)
    assert cls.summary(), f"{cls.__qualname__} needs a docstring (its first line is the summary)"
    assert issubclass(cls.Config, PluginConfig)
    cls.Config()  # every parameter has a default
    dumped = cls.Config().model_dump(mode="json")
    assert cls.Config.model_validate(dumped) == cls.Config(), "Config must round-trip through JSON"


@pytest.mark.parametrize("entry", entries(), ids=ids)
def test_every_plugin_follows_the_lifecycle(entry: PluginEntry):
    plugin, _ = build(entry)
    assert plugin.state is LifecycleState.CREATED
    if bring_up(plugin):
        assert plugin.state is LifecycleState.ACTIVE
        plugin.deactivate()
        assert plugin.state is LifecycleState.CONFIGURED
    close_all(plugin)
    assert plugin.state is LifecycleState.CLOSED
    plugin.close()  # idempotent


@pytest.mark.parametrize("entry", entries(), ids=ids)
def test_close_without_configure_is_safe(entry: PluginEntry):
    plugin, _ = build(entry)
    close_all(plugin)
    assert plugin.state is LifecycleState.CLOSED


@pytest.mark.parametrize("entry", entries(PluginKind.DEVICE), ids=ids)
def test_devices_return_ordered_messages_up_to_until(entry: PluginEntry):
    plugin, context = build(entry)
    if not bring_up(plugin):
        pytest.skip(f"{entry.name}: hardware not present (DeviceError on bring-up, as allowed)")
    try:
        stamps: list[float] = []
        for t in (0.25, 0.5, 1.0):
            if hasattr(context.clock, "sleep_until"):
                context.clock.sleep_until(t)
            messages = list(plugin.read(t))
            got = [stamp_of(m) for m in messages]
            assert all(s <= t + 1e-9 for s in got), f"{entry.name} returned messages stamped after until={t}"
            stamps += got
        if not getattr(plugin, "finite", False):
            assert stamps == sorted(stamps), f"{entry.name}: stamps out of order"
        if isinstance(plugin, Actuator):
            plugin.send(TrackCommand(1.0, 0.0, 0.0))
            plugin.stop()
    finally:
        close_all(plugin)


@pytest.mark.parametrize("entry", entries(PluginKind.PERCEPTION), ids=ids)
def test_perception_declares_its_inputs(entry: PluginEntry):
    inputs = getattr(entry.cls, "inputs", ())
    assert inputs, f"{entry.name} declares no inputs"
    assert all(isinstance(t, type) for t in inputs)
    plugin, _ = build(entry)
    assert isinstance(plugin, Perception)
    close_all(plugin)


def corridor_scan(stamp: float, width: float = 1.2, beams: int = 720) -> LaserScan:
    angles = -math.pi + np.arange(beams) * (2 * math.pi / beams)
    s = np.sin(angles)
    with np.errstate(divide="ignore"):
        r = np.where(s > 0, (width / 2) / s, np.where(s < 0, (-width / 2) / s, np.inf))
    # an end wall 4 m ahead gives the matcher something along the corridor
    c = np.cos(angles)
    with np.errstate(divide="ignore"):
        r = np.minimum(r, np.where(c > 0, 4.0 / c, np.inf))
    r[r > 12] = np.nan
    return LaserScan(Header(stamp, "laser"), -math.pi, math.pi - 2 * math.pi / beams, 2 * math.pi / beams,
                     0.0, 0.1, 0.15, 12.0, r.astype(np.float32))


@pytest.mark.parametrize("entry", entries(PluginKind.SLAM), ids=ids)
def test_slam_gives_one_pose_per_scan_and_a_map(entry: PluginEntry):
    plugin, _ = build(entry)
    assert bring_up(plugin)
    try:
        assert isinstance(plugin, Slam)
        for i in range(5):
            t = 0.1 * (i + 1)
            plugin.add_odometry(WheelOdometry(Header(t, "odom"), Pose2D(), 0.0, 0.0))
            pose = plugin.add_scan(corridor_scan(t))
            assert isinstance(pose, PoseStamped)
            assert pose.header.stamp == pytest.approx(t)
            assert math.hypot(pose.pose.x, pose.pose.y) < 0.1, "a robot at rest must not move"
        assert len(plugin.trajectory()) == 5
        grid = plugin.map()
        assert isinstance(grid, OccupancyGrid) and grid.data.size > 0
        assert (grid.data >= 65).any(), "walls seen by every scan must be occupied in the map"
    finally:
        close_all(plugin)


def open_grid() -> OccupancyGrid:
    data = np.zeros((40, 40), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[10:30, 20] = 100
    return OccupancyGrid(0.1, Pose2D(), data)


@pytest.mark.parametrize("entry", entries(PluginKind.PLANNER), ids=ids)
def test_planners_find_legal_paths_and_refuse_bad_starts(entry: PluginEntry):
    plugin, _ = build(entry)
    assert bring_up(plugin)
    try:
        assert isinstance(plugin, Planner)
        grid = open_grid()
        result = plugin.plan(grid, Pose2D(1.05, 2.05), Pose2D(3.05, 2.05))
        assert isinstance(result, PlanResult) and result.found, result.reason
        assert result.path is not None and len(result.path) >= 2
        assert np.hypot(*(result.path.points[0] - (1.05, 2.05))) < 0.2
        assert np.hypot(*(result.path.points[-1] - (3.05, 2.05))) < 0.2
        cells = [grid.world_to_cell(x, y) for x, y in result.path.points]
        assert all(grid.data[r, c] < 65 for r, c in cells), "path vertex inside an obstacle"
        try:
            bad = plugin.plan(grid, Pose2D(2.05, 2.05), Pose2D(3.05, 2.05))  # start inside the wall
        except PlanningError:
            pass
        else:
            assert not bad.found and bad.reason
    finally:
        close_all(plugin)


@pytest.mark.parametrize("entry", entries(PluginKind.CONTROLLER), ids=ids)
def test_controllers_follow_a_straight_path_within_limits(entry: PluginEntry):
    plugin, context = build(entry)
    assert bring_up(plugin)
    try:
        assert isinstance(plugin, Controller)
        path = Path(Header(0.0, "map"), np.column_stack((np.linspace(0, 5, 51), np.zeros(51))))
        cmd = plugin.compute(ControlInput(0.1, Pose2D(0.0, 0.0, 0.0), VelocityCommand(0.0, 0.0, 0.0), path))
        assert isinstance(cmd, VelocityCommand)
        assert math.isfinite(cmd.linear) and math.isfinite(cmd.angular)
        assert cmd.linear >= 0, "must not reverse on a straight path ahead"
        assert abs(cmd.linear) <= context.robot.max_linear_speed + 1e-9
        assert abs(cmd.angular) <= context.robot.max_angular_speed + 1e-9
    finally:
        close_all(plugin)
