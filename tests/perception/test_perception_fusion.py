"""Scan fusion (eq. 9): margin, fill, provenance, frames, staleness, mount transform."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from perception_scenes import Cable, Scene, cable_range_at_bearing, render_depth
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import REGISTRATION_SUFFIX, FusedScan, Header, LaserScan, ScanSource
from trenchbot.core.profile import Mount, RobotSpec
from trenchbot.plugins.perception.pseudo_laser_common import PSEUDO_FRAME
from trenchbot.plugins.perception.pseudo_laser_paper import PseudoLaserPaper
from trenchbot.plugins.perception.scan_fusion import ScanFusion, fuse_slots
from trenchbot.plugins.perception.scan_layout import SlotLayout

INC = 2 * math.pi / 720


def scan(ranges, stamp=0.0, frame="laser", range_min=0.15, range_max=12.0) -> LaserScan:
    r = np.asarray(ranges, dtype=np.float32)
    return LaserScan(
        Header(stamp, frame), -math.pi, -math.pi + (r.size - 1) * INC, INC, 1e-4, 0.1, range_min, range_max, r,
        intensities=np.full(r.size, 47.0, dtype=np.float32),
    )


def make(params=None, robot=None) -> ScanFusion:
    stage = ScanFusion(params or {}, context=RuntimeContext(robot=robot))
    stage.setup()
    return stage


def test_eq9_margin_fill_and_provenance() -> None:
    lidar = np.array([2.0, 2.0, 2.0, np.nan, np.nan, 1.0], dtype=np.float32)
    depth = np.array([1.94, 1.96, np.nan, 0.8, np.nan, 1.5], dtype=np.float32)
    ranges, source = fuse_slots(lidar, depth, margin=0.05)
    assert ranges[0] == pytest.approx(1.94)  # 6 cm nearer: replaced
    assert ranges[1] == pytest.approx(2.0)  # 4 cm nearer: within the margin, LIDAR kept
    assert ranges[2] == pytest.approx(2.0)
    assert ranges[3] == pytest.approx(0.8)  # LIDAR empty: filled
    assert math.isnan(ranges[4])
    assert ranges[5] == pytest.approx(1.0)  # depth farther: LIDAR kept
    L, D, N = ScanSource.LIDAR.value, ScanSource.DEPTH.value, ScanSource.NONE.value
    assert list(source) == [D, L, L, D, N, L]
    ranges, source = fuse_slots(lidar, depth, margin=0.05, fill_invalid=False)
    assert math.isnan(ranges[3]) and source[3] == N
    ranges, _ = fuse_slots(lidar, depth, margin=0.03)
    assert ranges[1] == pytest.approx(1.96)
    with pytest.raises(PerceptionError, match="slots"):
        fuse_slots(lidar, depth[:3])


def test_plugin_fuses_latest_pseudo_scan_and_counts() -> None:
    stage = make()
    lidar = np.full(720, 3.0, dtype=np.float32)
    lidar[100] = np.nan
    pseudo = np.full(720, np.nan, dtype=np.float32)
    pseudo[360] = 1.0
    pseudo[100] = 2.0
    assert stage.process(scan(pseudo, 0.95, PSEUDO_FRAME, range_min=0.0)) == []
    (fused,) = stage.process(scan(lidar, 1.0))
    assert isinstance(fused, FusedScan)
    assert fused.scan.header == Header(1.0, "base_link")
    assert fused.scan.ranges[360] == pytest.approx(1.0) and fused.scan.ranges[100] == pytest.approx(2.0)
    assert fused.count(ScanSource.DEPTH) == 2 and fused.count(ScanSource.LIDAR) == 718
    assert fused.scan.intensities[360] == 0.0 and fused.scan.intensities[0] == 47.0
    assert fused.scan.time_increment == pytest.approx(1e-4)
    stats = stage.stats()
    assert stats["depth_nearer"] == 1 and stats["depth_filled"] == 1 and stats["fused_with_depth"] == 1


def test_a_registration_pseudo_scan_rides_along_as_its_own_fusion() -> None:
    stage = make()
    lidar = np.full(720, 3.0, dtype=np.float32)
    pseudo = np.full(720, np.nan, dtype=np.float32)
    pseudo[360], pseudo[361] = 1.0, 1.0  # the obstacle scan: the nearest pixels
    sharp = np.full(720, np.nan, dtype=np.float32)
    sharp[360] = 1.01  # the registration scan: a centimetre farther, one slot narrower
    assert stage.process(scan(pseudo, 0.95, PSEUDO_FRAME, range_min=0.0)) == []
    assert stage.process(scan(sharp, 0.95, PSEUDO_FRAME + REGISTRATION_SUFFIX, range_min=0.0)) == []
    (fused,) = stage.process(scan(lidar, 1.0))
    assert fused.scan.ranges[360] == pytest.approx(1.0) and fused.count(ScanSource.DEPTH) == 2
    reg = fused.registration
    assert reg is not None and fused.for_registration() is reg
    assert reg.scan.ranges[360] == pytest.approx(1.01) and reg.scan.ranges[361] == pytest.approx(3.0)
    assert reg.count(ScanSource.DEPTH) == 1 and reg.scan.header == fused.scan.header
    assert stage.stats()["scans"] == 1 and stage.stats()["depth_nearer"] == 2  # counted once, for the main fusion
    # a registration scan of another depth frame than the obstacle scan in use is not fused
    stage.process(scan(pseudo, 1.05, PSEUDO_FRAME, range_min=0.0))
    (fused,) = stage.process(scan(lidar, 1.1))
    assert fused.registration is None and fused.for_registration() is fused


def test_stale_or_missing_pseudo_scans_are_not_used() -> None:
    stage = make({"max_pseudo_age_s": 0.2})
    lidar = np.full(720, 3.0, dtype=np.float32)
    (fused,) = stage.process(scan(lidar, 0.5))
    assert fused.count(ScanSource.LIDAR) == 720
    pseudo = np.full(720, np.nan, dtype=np.float32)
    pseudo[360] = 1.0
    stage.process(scan(pseudo, 1.0, PSEUDO_FRAME))
    (fused,) = stage.process(scan(lidar, 1.5))  # 0.5 s old
    assert fused.count(ScanSource.DEPTH) == 0 and fused.scan.ranges[360] == pytest.approx(3.0)
    (fused,) = stage.process(scan(lidar, 1.15))  # 0.15 s: fresh enough
    assert fused.count(ScanSource.DEPTH) == 1
    assert stage.stats()["stale_pseudo"] == 1 and stage.stats()["no_pseudo"] == 1


def test_other_frames_are_ignored_and_lidar_frame_is_configurable() -> None:
    stage = make({"lidar_frame": "laser_deskewed"})
    lidar = np.full(720, 3.0, dtype=np.float32)
    assert stage.process(scan(lidar, 1.0, "laser")) == []
    assert len(stage.process(scan(lidar, 1.0, "laser_deskewed"))) == 1
    assert stage.stats()["ignored_scans"] == 1


def test_lidar_mount_offset_moves_scan_into_base_frame() -> None:
    robot = RobotSpec(sensors={**RobotSpec().sensors, "lidar": Mount(x=0.10, z=0.16, yaw_deg=180.0)})
    stage = make(robot=robot)
    # LIDAR mounted backwards 10 cm ahead of base_link: a return at 1 m on its bearing 0 is 0.9 m
    # behind base_link (bearing pi); one at 1 m on its bearing pi is 1.1 m ahead.
    lidar = np.full(720, np.nan, dtype=np.float32)
    lidar[360] = 1.0
    lidar[0] = 1.0
    (fused,) = stage.process(scan(lidar, 0.0))
    assert fused.scan.ranges[0] == pytest.approx(0.9, abs=1e-5)
    assert fused.scan.ranges[360] == pytest.approx(1.1, abs=1e-5)
    assert fused.count(ScanSource.LIDAR) == 2
    assert fused.scan.time_increment == 0.0  # beams were re-binned


def test_pseudo_scan_with_another_layout_is_resampled() -> None:
    stage = make()
    coarse = SlotLayout(360, -math.pi, 2 * math.pi / 360)
    pseudo = coarse.empty_scan(Header(0.0, PSEUDO_FRAME), 0.0, 10.0)
    pseudo.ranges[coarse.index(0.0)] = 1.0
    stage.process(pseudo)
    (fused,) = stage.process(scan(np.full(720, 3.0), 0.0))
    assert fused.scan.ranges[360] == pytest.approx(1.0)


def test_cable_from_depth_replaces_far_wall_in_fused_scan() -> None:
    """Synthetic version of the Must-show: the LIDAR plane (0.16 m) passes under the cable."""
    cable = Cable(x=0.85, z=0.27, radius=0.012, y0=-0.3, y1=0.3)
    pseudo = PseudoLaserPaper({}, context=RuntimeContext())
    pseudo.setup()
    (pscan,) = pseudo.process(render_depth(Scene(cables=[cable]), stamp=1.0))
    wall = np.full(720, 5.0, dtype=np.float32)  # the LIDAR sees the far end of the trench only
    fusion = make()
    fusion.process(pscan)
    (fused,) = fusion.process(scan(wall, 1.02))
    depth_slots = np.nonzero(fused.source == ScanSource.DEPTH.value)[0]
    assert depth_slots.size > 30
    for slot in depth_slots:
        bearing = fused.scan.angles[slot]
        assert fused.scan.ranges[slot] == pytest.approx(cable_range_at_bearing(cable, bearing), abs=0.03)


slot_values = st.one_of(st.just(float("nan")), st.floats(0.0625, 15.0, allow_nan=False, width=32))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(slot_values, slot_values), min_size=1, max_size=64), st.floats(0.0, 0.5))
def test_eq9_invariants(pairs, margin: float) -> None:
    lidar = np.array([p[0] for p in pairs], dtype=np.float32)
    depth = np.array([p[1] for p in pairs], dtype=np.float32)
    ranges, source = fuse_slots(lidar, depth, margin=margin)
    from_depth = source == ScanSource.DEPTH.value
    from_lidar = source == ScanSource.LIDAR.value
    none = source == ScanSource.NONE.value
    assert np.array_equal(ranges[from_depth], depth[from_depth])
    assert np.array_equal(ranges[from_lidar], lidar[from_lidar])
    assert np.all(np.isnan(ranges[none])) and np.all(np.isnan(lidar[none]) & np.isnan(depth[none]))
    # Fusion never makes a slot farther than the LIDAR had it, nor drops a valid LIDAR return.
    lid_ok = np.isfinite(lidar)
    assert np.all(ranges[lid_ok] <= lidar[lid_ok])
    assert np.all(np.isfinite(ranges[lid_ok]))
    # Depth wins exactly where it is nearer by more than the margin, or the LIDAR slot is empty.
    with np.errstate(invalid="ignore"):
        expected = np.isfinite(depth) & (~lid_ok | (lidar - depth > np.float32(margin)))
    assert np.array_equal(from_depth, expected)
