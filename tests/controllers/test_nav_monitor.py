"""The bench's ground-truth mission figures: distance driven and the part of it the driving added."""

from __future__ import annotations

import math

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import GROUND_TRUTH_FRAME, Header, Pose2D, PoseStamped, VelocityCommand
from trenchbot.plugins.controllers.monitor import NavigationMonitor


def drive(poses: list[tuple[float, float]]) -> dict:
    monitor = NavigationMonitor({}, context=RuntimeContext())
    monitor.setup()
    for k, (x, y) in enumerate(poses):
        monitor.on_message("sim", PoseStamped(Header(0.1 * k, GROUND_TRUTH_FRAME), Pose2D(x, y, 0.0)))
        monitor.on_message("runtime", VelocityCommand(0.1 * k, 0.2, 0.0))
    return monitor.report()


def test_a_straight_drive_has_no_excess() -> None:
    report = drive([(0.02 * k, 0.0) for k in range(101)])
    assert report["path_length_m"] == pytest.approx(2.0)
    assert report["path_excess_m"] == pytest.approx(0.0, abs=1e-9)


def test_a_detour_adds_its_detour_to_the_chord() -> None:
    # out 0.3 m sideways over 1 m, back over 1 m: 2 * (sqrt(1 + 0.09) - 1) more than the 2 m chord
    poses = [(0.01 * k, 0.003 * k) for k in range(101)] + [(1.0 + 0.01 * k, 0.3 - 0.003 * k) for k in range(1, 101)]
    report = drive(poses)
    assert report["path_excess_m"] == pytest.approx(2 * (math.sqrt(1.09) - 1), abs=1e-4)
    assert report["path_length_m"] == pytest.approx(2.0 + report["path_excess_m"], abs=1e-4)
