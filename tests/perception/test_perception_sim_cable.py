"""Must-show on the simulator: a hanging cable above the LIDAR plane and below the robot's top.

The raw LIDAR scan (plane at 0.16 m) passes under the cable; the depth camera sees it; the fused
scan has it at the right bearing (within one 0.5 deg slot) and range (within 3 cm).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

sim_world = pytest.importorskip("trenchbot.sim.world", reason="the simulator (trenchbot.sim) is not available")
sim = pytest.importorskip("trenchbot.sim.simulator", reason="the simulator (trenchbot.sim) is not available")

from trenchbot.core.context import RuntimeContext  # noqa: E402
from trenchbot.core.messages import Attitude, AttitudeEstimate, Header, ScanSource  # noqa: E402
from trenchbot.plugins.perception.pseudo_laser_geometric import PseudoLaserGeometric  # noqa: E402
from trenchbot.plugins.perception.pseudo_laser_paper import PseudoLaserPaper  # noqa: E402
from trenchbot.plugins.perception.scan_fusion import ScanFusion  # noqa: E402

CABLE_AT, CABLE_HEIGHT, CABLE_DIAMETER = 3.0, 0.25, 0.03
SLOT = 2 * math.pi / 720


def cable_world():
    return sim_world.World.model_validate(
        {
            "name": "hanging-cable",
            "trench": {"width": 1.2, "depth": 1.5, "sections": [{"type": "straight", "length": 6.0}]},
            "floor": {"roughness": {"amplitude": 0.0}},
            "brackets": {"enabled": False},
            "hanging_cables": [
                {"at": CABLE_AT, "height": CABLE_HEIGHT, "sag": 0.05, "diameter": CABLE_DIAMETER}
            ],
        }
    )


@pytest.fixture(scope="module")
def world():
    return cable_world()


def fuse(snap, pseudo_cls):
    ctx = RuntimeContext(robot=snap.robot)
    pseudo = pseudo_cls({}, context=ctx, instance_id="pseudo")
    fusion = ScanFusion({}, context=ctx, instance_id="fusion")
    pseudo.setup()
    fusion.setup()
    att = AttitudeEstimate(Header(snap.scan.header.stamp, "base_link"), Attitude(snap.pose.roll, snap.pose.pitch), 0.0)
    pseudo.process(att)
    pscan, *registration = pseudo.process(snap.depth)  # the geometric variant adds its registration scan
    for scan in (pscan, *registration):
        fusion.process(scan)
    (fused,) = fusion.process(snap.scan)
    return pscan, fused


@pytest.mark.parametrize("pseudo_cls", [PseudoLaserPaper, PseudoLaserGeometric])
@pytest.mark.parametrize("yaw_deg", [0.0, 12.0])
def test_raw_scan_misses_cable_fused_scan_has_it(world, pseudo_cls, yaw_deg: float) -> None:
    standoff = 0.95  # base_link to the cable's axis, perpendicular (the camera's 0.6 m minimum is 0.22 m ahead)
    yaw = math.radians(yaw_deg)
    snap = sim.snapshot(world, CABLE_AT - standoff, 0.0, yaw, pitch_deg=0.0, roll_deg=0.0)
    _, fused = fuse(snap, pseudo_cls)
    near = standoff - CABLE_DIAMETER / 2  # perpendicular distance to the cable's near side
    # The cable runs across the trench (along world y): seen from the robot, its nearest point is at
    # bearing -yaw and a slot at bearing b sees it at near / cos(b + yaw), within the trench walls.
    angles = fused.scan.angles
    rel = angles + yaw
    lateral = near * np.tan(rel)
    in_span = (np.abs(rel) < math.radians(20)) & (np.abs(lateral) < 0.5)
    expected = near / np.cos(rel)

    # Raw LIDAR (0.16 m plane) passes under the cable: nothing within 0.5 m of it in those slots.
    raw = snap.scan.ranges
    assert np.all(~np.isfinite(raw[in_span]) | (raw[in_span] > expected[in_span] + 0.5))

    # Fused: the cable, from the depth camera, in every slot of its span the camera covers.
    seen = in_span & (fused.source == ScanSource.DEPTH.value)
    assert seen.sum() >= 25
    err = np.abs(fused.scan.ranges[seen] - expected[seen])
    assert err.max() < 0.03, f"range error up to {err.max():.3f} m"
    # The nearest fused return across the cable's span is its nearest point: bearing -yaw within one slot.
    nearest = np.nanargmin(np.where(in_span, fused.scan.ranges, np.inf))
    assert fused.source[nearest] == ScanSource.DEPTH.value
    assert abs(angles[nearest] + yaw) <= SLOT * 1.01
    assert fused.scan.ranges[nearest] == pytest.approx(near, abs=0.03)


def test_snapshot_png_draws_raw_pseudo_and_fused(world, tmp_path) -> None:
    plot = pytest.importorskip("trenchbot.sim.plot")
    snap = sim.snapshot(world, CABLE_AT - 0.95, 0.0, 0.0, pitch_deg=0.0, roll_deg=0.0)
    drawn = plot.plot_snapshot(snap, tmp_path / "snap.png")
    assert "perception_error" not in drawn, drawn
    assert drawn["raw_points"] > 0 and drawn["pseudo_points"] > 25 and drawn["fused_points"] >= drawn["raw_points"]
    assert (tmp_path / "snap.png").stat().st_size > 10_000
