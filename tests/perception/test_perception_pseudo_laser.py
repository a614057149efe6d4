"""Depth -> pseudo-laser: each of eqs. 1-8 analytically, both variants on synthetic depth images."""

from __future__ import annotations

import math

import numpy as np
import pytest
from perception_scenes import (
    ASTRA_QVGA,
    Box,
    Cable,
    Scene,
    cable_range_at_bearing,
    render_depth,
)
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, PerceptionError
from trenchbot.core.messages import (
    Attitude,
    AttitudeEstimate,
    CameraIntrinsics,
    DepthImage,
    Header,
    LaserScan,
)
from trenchbot.core.profile import Mount, RobotSpec
from trenchbot.plugins.perception import pseudo_laser_paper as paper
from trenchbot.plugins.perception.pseudo_laser_common import PSEUDO_FRAME
from trenchbot.plugins.perception.pseudo_laser_geometric import PseudoLaserGeometric
from trenchbot.plugins.perception.pseudo_laser_paper import PseudoLaserPaper
from trenchbot.plugins.perception.scan_layout import SlotLayout, bin_min_range

H1, VFOV_HALF = 0.25, math.radians(45.5 / 2)


def make(cls, params=None, robot: RobotSpec | None = None):
    stage = cls(params or {}, context=RuntimeContext(robot=robot))
    stage.setup()
    return stage


# --------------------------------------------------------------------------- the equations


def test_eq2_alpha() -> None:
    assert paper.eq2_alpha(0.25, 0.25) == pytest.approx(math.pi / 4)
    assert paper.eq2_alpha(math.sqrt(3) * 0.25, 0.25) == pytest.approx(math.pi / 3)


def test_eq1_projection_height_level_camera_spans_twice_its_height() -> None:
    # Lower edge of a level camera meets the floor at D = h1 / tan(theta/2); the upper edge is then
    # as far above the camera as the floor is below it: h4 = 2 * h1.
    distance = H1 / math.tan(VFOV_HALF)
    assert paper.eq1_projection_height(H1, distance, 2 * VFOV_HALF) == pytest.approx(2 * H1)
    # Camera tilted down so that its upper edge is horizontal: theta = pi/2 - alpha -> h4 = h1.
    alpha = paper.eq2_alpha(0.5, H1)
    assert paper.eq1_projection_height(H1, 0.5, math.pi / 2 - alpha) == pytest.approx(H1)


def test_eq3_out_of_reach_and_pitch_sign() -> None:
    assert paper.eq3_out_of_reach(0.5, 0.4, 0.0, 0.6) == pytest.approx(0.1)
    # Nose down (positive pitch) lowers h3: more of the image is kept at the top.
    assert paper.eq3_out_of_reach(0.5, 0.4, math.radians(5), 0.6) == pytest.approx(0.1 - 0.6 * math.tan(math.radians(5)))


def test_row_band_rounds_inwards_and_clips() -> None:
    # rows * h2 / h4 = 240 * 0.09 / 0.5 = 43.2 -> 44; rows * (h4 - h3) / h4 = 240 * 0.4 / 0.5 = 192.
    assert paper.row_band(240, 0.09, 0.1, 0.5) == (44, 192)
    assert paper.row_band(240, 0.09, -1.0, 0.5) == (44, 240)  # top beyond the image: clipped
    assert paper.row_band(240, 0.6, 0.1, 0.5) == (240, 240)  # empty band
    assert paper.band_rows_from_top(240, (44, 192)) == slice(48, 196)
    with pytest.raises(PerceptionError, match="h4"):
        paper.row_band(240, 0.09, 0.1, 0.0)


def test_eq4_nearest_depth_per_column_inside_the_band_only() -> None:
    depth = np.full((6, 3), 2.0, dtype=np.float32)
    depth[0, 0] = 0.7  # outside the band (row 0)
    depth[2, 0] = 1.5
    depth[3, 1] = 0.0  # no return
    depth[:, 2] = np.nan
    depth[4, 1] = 9.0  # beyond range
    nearest = paper.eq4_nearest_depth(depth, slice(1, 5), 0.6, 8.0)
    assert nearest[0] == pytest.approx(1.5)
    assert nearest[1] == pytest.approx(2.0)
    assert math.isnan(nearest[2])


def test_eq5_to_eq8_pinhole_bearing_slot_range() -> None:
    fx, cx, z = 300.0, 159.5, 2.0
    u, w = paper.eq5_camera_plane([cx, cx + fx, cx - fx], [z, z, z], fx, cx)
    assert u == pytest.approx([0.0, z, -z])
    assert w == pytest.approx([z, z, z])
    theta = paper.eq6_bearing_deg(u, w)
    assert theta == pytest.approx([0.0, 45.0, -45.0])
    assert list(paper.eq7_slot(theta)) == [0, 90, 630]
    assert paper.eq8_range(u, w) == pytest.approx([z, z * math.sqrt(2), z * math.sqrt(2)])


def test_slot_layout_maps_paper_slot_to_scan_slot() -> None:
    layout = SlotLayout()
    bearings = np.radians([0.0, 45.0, -45.0, 179.9, -180.0])
    # Paper's N counts from bearing 0; trenchbot's scans start at -pi: slot = (N + 360) mod 720.
    assert list(layout.index(bearings)) == [(n + 360) % 720 for n in paper.eq7_slot(np.degrees(bearings))]
    ranges = bin_min_range([1.0, 2.0, 0.0], [0.0, 0.0, -3.0], layout)
    assert ranges[360] == pytest.approx(1.0)  # nearest of the two along +x
    assert ranges[180] == pytest.approx(3.0)  # -90 deg
    assert np.count_nonzero(np.isfinite(ranges)) == 2


# --------------------------------------------------------------------------- paper variant geometry


def test_paper_variant_default_detection_distance_is_where_the_view_meets_the_floor() -> None:
    stage = make(PseudoLaserPaper)
    geo = stage.geometry(ASTRA_QVGA)
    up, down = paper.shooting_angles(ASTRA_QVGA)
    assert up + down == pytest.approx(math.radians(45.5), abs=1e-9)
    assert geo.detection_distance == pytest.approx(H1 / math.tan(down))
    assert geo.front_distance == pytest.approx(0.25 - 0.22)
    assert geo.h4 == pytest.approx(2 * H1)
    assert geo.band(240, 0.0) == (44, 192)  # h2 = 0.09, top 0.35 + 0.05
    # The band's lowest row (from bottom 44) meets the floor at z = h1 / tan(depression of that row).
    row = 240 - 44 - 1
    assert geo.max_depth == pytest.approx(H1 / ((row - ASTRA_QVGA.cy) / ASTRA_QVGA.fy) - 0.05)


def test_paper_variant_literal_turning_radius_and_errors() -> None:
    stage = make(PseudoLaserPaper, {"turning_radius": 0.3})
    assert stage.geometry(ASTRA_QVGA).detection_distance == pytest.approx(0.33)
    with pytest.raises(ConfigError, match="unknown key"):
        PseudoLaserPaper({"margin": 1.0})
    with pytest.raises(PerceptionError, match="no obstacle band"):
        make(PseudoLaserPaper, {"step_height": 0.5})
    up_tilted = RobotSpec(sensors={"depth": Mount(x=0.22, z=0.25, pitch_deg=-30.0)})
    with pytest.raises(PerceptionError, match="never meets the floor"):
        make(PseudoLaserPaper, robot=up_tilted).geometry(ASTRA_QVGA)


# --------------------------------------------------------------------------- both variants


def wall_scene(x_face: float = 0.95) -> Scene:
    return Scene(boxes=[Box((x_face, -1.0, 0.0), (x_face + 0.3, 1.0, 1.0))])


@pytest.mark.parametrize("cls", [PseudoLaserPaper, PseudoLaserGeometric])
def test_wall_ahead_is_at_the_analytic_range_in_every_seen_slot(cls) -> None:
    stage = make(cls)
    scan = stage.convert(render_depth(wall_scene(0.95)))
    assert isinstance(scan, LaserScan) and scan.header.frame_id == PSEUDO_FRAME
    assert scan.ranges.size == 720 and scan.angle_min == pytest.approx(-math.pi)
    valid = scan.valid_mask
    # The camera (at x = 0.22) sees +-29.2 deg: wall points up to |y| = 0.73 tan(29.2 deg), i.e.
    # +-23.2 deg from base_link: 93 slots, each the wall at x / cos(bearing) (slot centre).
    half = math.atan(0.73 * math.tan(math.radians(29.2)) / 0.95)
    assert abs(valid.sum() - 2 * math.degrees(half) / 0.5) <= 2
    bearings = scan.angles[valid]
    assert np.all(np.abs(bearings) < half + math.radians(0.5))
    assert np.abs(scan.ranges[valid] - 0.95 / np.cos(bearings)).max() < 0.01


def test_variants_agree_on_flat_ground() -> None:
    scene = Scene(
        boxes=[
            Box((0.90, -1.0, 0.0), (1.20, 1.0, 1.0)),  # wall
            Box((0.75, 0.10, 0.0), (0.85, 0.25, 0.20)),  # low box, taller than a step
            Box((0.80, -0.35, 0.30), (0.90, -0.20, 0.60)),  # hanging bracket, lower edge below the top
            Box((0.70, -0.10, 0.0), (0.80, 0.00, 0.06)),  # climbable step: not an obstacle
        ],
        cables=[Cable(x=0.82, z=0.28, radius=0.015)],
    )
    image = render_depth(scene)
    a = make(PseudoLaserPaper).convert(image)
    # Eq. 4 files each column's nearest point into a slot; so does the geometric variant by default
    # (``slot_sampling: nearest``, ``gate_sigmas: 0``; the other settings are tested below).
    b = make(PseudoLaserGeometric).convert(image)
    # Eq. 4 keeps one point per image column; seen from base_link (22 cm behind the camera) a
    # column's farther points can fall in another slot, so at most a slot or two at an occlusion
    # edge may differ in validity. Everywhere else the two agree within a centimetre.
    assert a.valid_mask.sum() > 80
    assert np.count_nonzero(a.valid_mask != b.valid_mask) <= 2
    assert np.nanmax(np.abs(a.ranges - b.ranges)) < 0.01
    # The step (6 cm < 9 cm) is not an obstacle; the cable is.
    step_bearing = math.atan2(-0.05, 0.70)
    slot = SlotLayout().index(step_bearing)
    assert a.ranges[slot] > 0.80


def test_variants_differ_as_expected_on_a_pitched_robot() -> None:
    pitch = math.radians(5.0)  # nose down
    level_cut = make(PseudoLaserPaper, {"floor_cut": "level"})
    live_cut, geo_stage = make(PseudoLaserPaper), make(PseudoLaserGeometric)
    # 1. Floor only: levelled back-projection sees nothing. The paper's band, whose lower edge eq. 3
    #    does not correct for pitch, now meets the floor short of the level-robot cut -> phantoms.
    floor = render_depth(Scene(), pitch=pitch)
    assert not geo_stage.convert(floor, roll=0.0, pitch=pitch).valid_mask.any()
    phantom = level_cut.convert(floor, roll=0.0, pitch=pitch)
    assert phantom.valid_mask.sum() > 80
    # ...where the band's lowest row meets the pitched floor (predicted analytically): camera at
    # height -0.22 sin(p) + 0.25 cos(p); the row's ray descends at sin(p) + s cos(p) per unit of
    # optical depth (s = (row - cy) / fy); planar range = camera x (0.22) + optical depth.
    k = ASTRA_QVGA
    lowest_row = 240 - level_cut.geometry(k).band(240, pitch)[0] - 1
    s = (lowest_row - k.cy) / k.fy
    cam_height = -0.22 * math.sin(pitch) + 0.25 * math.cos(pitch)
    depth_ahead = cam_height / (math.sin(pitch) + s * math.cos(pitch))
    assert depth_ahead < level_cut.geometry(k).max_depth
    assert phantom.ranges[360] == pytest.approx(0.22 + depth_ahead, abs=0.005)
    # The live floor cut removes the phantoms, at the price of range: a wall 0.95 m ahead (0.73 m
    # from the camera) is beyond the shortened cut, while the geometric variant still sees it.
    assert live_cut.floor_depth(k, live_cut.geometry(k).band(240, pitch), 0.0, pitch)[160] == pytest.approx(
        depth_ahead, abs=1e-3
    )
    assert not live_cut.convert(floor, roll=0.0, pitch=pitch).valid_mask.any()
    wall = render_depth(wall_scene(0.95), pitch=pitch)
    assert not live_cut.convert(wall, roll=0.0, pitch=pitch).valid_mask.any()
    seen = geo_stage.convert(wall, roll=0.0, pitch=pitch)
    assert seen.valid_mask.sum() > 80
    assert np.abs(seen.ranges[seen.valid_mask] - 0.95 / np.cos(seen.angles[seen.valid_mask])).max() < 0.01
    # 2. Without the live pitch the geometric variant would also see that floor; with it, none.
    assert geo_stage.convert(floor, roll=0.0, pitch=0.0).valid_mask.any()
    # 3. A low obstacle (0.10-0.14 m, just above a step) stays at the same range under pitch for
    #    the geometric variant.
    low = Scene(boxes=[Box((0.85, -1.0, 0.10), (1.0, 1.0, 0.14))], floor=False)
    level_scan = geo_stage.convert(render_depth(low), roll=0.0, pitch=0.0)
    pitched_scan = geo_stage.convert(render_depth(low, pitch=pitch), roll=0.0, pitch=pitch)
    assert level_scan.valid_mask.sum() > 80
    both = level_scan.valid_mask & pitched_scan.valid_mask
    assert both.sum() > 80
    inner = np.nonzero(both)[0][2:-2]  # the outermost slots see a different edge of the box
    assert np.abs(level_scan.ranges[inner] - 0.85 / np.cos(level_scan.angles[inner])).max() < 0.01
    assert np.abs(level_scan.ranges[inner] - pitched_scan.ranges[inner]).max() < 0.01


def test_paper_variant_top_of_band_follows_pitch() -> None:
    stage = make(PseudoLaserPaper)
    geo = stage.geometry(ASTRA_QVGA)
    lo0, hi0 = geo.band(240, 0.0)
    lo1, hi1 = geo.band(240, math.radians(5))
    assert lo1 == lo0  # eq. 3 leaves the lower edge alone
    expected_hi = math.floor(240 * (geo.h_top + geo.detection_distance * math.tan(math.radians(5))) / geo.h4)
    assert hi1 == expected_hi > hi0


def test_geometric_variant_uses_roll() -> None:
    roll = math.radians(8.0)
    stage = make(PseudoLaserGeometric)
    floor = render_depth(Scene(), roll=roll)
    assert not stage.convert(floor, roll=roll, pitch=0.0).valid_mask.any()
    assert stage.convert(floor, roll=0.0, pitch=0.0).valid_mask.any()


@pytest.mark.parametrize("cls", [PseudoLaserPaper, PseudoLaserGeometric])
def test_obstacle_above_the_top_is_ignored_below_it_is_kept(cls) -> None:
    above = Scene(boxes=[Box((0.85, -1.0, 0.46), (1.0, 1.0, 1.0))], floor=False)
    below = Scene(boxes=[Box((0.85, -1.0, 0.36), (1.0, 1.0, 1.0))], floor=False)
    stage = make(cls)
    assert not stage.convert(render_depth(above)).valid_mask.any()
    assert stage.convert(render_depth(below)).valid_mask.sum() > 80


@pytest.mark.parametrize("cls", [PseudoLaserPaper, PseudoLaserGeometric])
def test_hanging_cable_is_at_its_range_and_bearing(cls) -> None:
    cable = Cable(x=0.85, z=0.27, radius=0.012, y0=-0.3, y1=0.3)
    stage = make(cls)
    scan = stage.convert(render_depth(Scene(cables=[cable])))
    valid = scan.valid_mask
    bearings = scan.angles[valid]
    expected = np.array([cable_range_at_bearing(cable, b) for b in bearings])
    assert valid.sum() > 30
    assert np.abs(scan.ranges[valid] - expected).max() < 0.01
    assert np.all(np.abs(np.tan(bearings) * cable.x) < 0.32)  # only where the cable spans


def test_attitude_messages_drive_the_live_pitch_and_expire() -> None:
    stage = make(PseudoLaserGeometric)
    pitch = math.radians(6.0)
    floor = render_depth(Scene(), pitch=pitch, stamp=1.0)
    assert stage.process(AttitudeEstimate(Header(0.99, "base_link"), Attitude(0.0, pitch, 0.0), 0.0)) == []
    scan, _registration = stage.process(floor)
    assert not scan.valid_mask.any()
    assert stage.frames_with_attitude == 1
    stale = render_depth(Scene(), pitch=pitch, stamp=5.0)
    scan, _registration = stage.process(stale)  # attitude 4 s old: level assumed
    assert scan.valid_mask.any()
    off = make(PseudoLaserGeometric, {"use_attitude": False})
    off.process(AttitudeEstimate(Header(0.99, "base_link"), Attitude(0.0, pitch, 0.0), 0.0))
    assert off.process(floor)[0].valid_mask.any()


def test_mount_offset_and_yaw_are_applied() -> None:
    robot = RobotSpec(sensors={"depth": Mount(x=0.10, y=0.05, z=0.25, yaw_deg=90.0)})
    wall = Scene(boxes=[Box((-1.0, 0.85, 0.0), (1.0, 1.2, 1.0))])
    # Render from the same mount: the camera looks along +y.
    image = render_depth(wall, mount=robot.mount("depth"))
    for cls in (PseudoLaserPaper, PseudoLaserGeometric):
        scan = make(cls, robot=robot).convert(image)
        valid = scan.valid_mask
        b = scan.angles[valid]
        # The wall seen from the camera at (0.10, 0.05) spans x = 0.10 -+ 0.80 tan(29.2 deg).
        spread = 0.80 * math.tan(math.radians(29.2))
        first, last = math.atan2(0.85, 0.10 + spread), math.atan2(0.85, 0.10 - spread)
        assert b.min() > first - math.radians(0.6) and b.max() < last + math.radians(0.6)
        assert b.min() < first + math.radians(1.5) and b.max() > last - math.radians(1.5)
        # Base-frame range along bearing b to the plane y = 0.85.
        assert valid.sum() > 80
        assert np.abs(scan.ranges[valid] - 0.85 / np.sin(b)).max() < 0.012


def test_bad_depth_images_raise_typed_errors() -> None:
    k = CameraIntrinsics(4, 3, 10.0, 10.0, 1.5, 1.0)
    with pytest.raises(ValueError, match="does not match"):
        DepthImage(Header(0.0, "cam"), np.zeros((2, 2)), k)
    stage = make(PseudoLaserPaper)
    image = DepthImage(Header(0.0, "cam"), np.zeros((3, 4)), k)
    image.depth = np.zeros(0, dtype=np.float32)
    with pytest.raises(PerceptionError, match="shape"):
        stage.convert(image)


def test_paper_live_floor_cut_follows_roll() -> None:
    roll = math.radians(4.0)
    floor = render_depth(Scene(), roll=roll)
    assert make(PseudoLaserPaper, {"floor_cut": "level"}).convert(floor, roll=roll, pitch=0.0).valid_mask.any()
    assert not make(PseudoLaserPaper).convert(floor, roll=roll, pitch=0.0).valid_mask.any()
    # A fixed max_depth replaces the floor cut altogether.
    capped = make(PseudoLaserPaper, {"max_depth": 0.7}).convert(render_depth(wall_scene(0.95)))
    assert not capped.valid_mask.any()  # the wall is 0.73 m from the camera


# --------------------------------------------------------------------------- slot sampling (geometric)

SIDE_WALL_Y = 0.42


def _side_wall_errors(params: dict, image: DepthImage) -> tuple[np.ndarray, np.ndarray]:
    """(bearing, range - truth) of the slots between 8 and 25 deg that see the wall at y = 0.42."""
    scan = make(PseudoLaserGeometric, params).convert(image)
    bearings = scan.angles
    band = (np.degrees(bearings) > 8) & (np.degrees(bearings) < 25) & scan.valid_mask
    truth = SIDE_WALL_Y / np.sin(bearings[band])
    return bearings[band], scan.ranges[band] - truth


def test_ray_sampling_puts_a_grazing_wall_where_the_slot_ray_meets_it() -> None:
    # A wall beside the robot, seen at 8-25 deg: a slot spans up to 6 cm of range along it. The
    # nearest pixel in the slot lies at the slot's outer edge, so a "nearest" scan draws the wall
    # short and bent inwards; the pixels on the slot's own ray put it where the ray meets the wall.
    image = render_depth(Scene(boxes=[Box((0.5, SIDE_WALL_Y, 0.0), (6.0, 0.6, 1.0))], floor=False))
    _, nearest = _side_wall_errors({"slot_sampling": "nearest", "gate_sigmas": 0}, image)
    bearings, ray = _side_wall_errors({"slot_sampling": "ray", "gate_sigmas": 0}, image)
    assert bearings.size > 25
    assert nearest.mean() < -0.01
    assert abs(ray.mean()) < 0.002
    # Half a pixel (0.1 deg) of bearing moves a grazing point by r / tan(theta) * 0.1 deg along it.
    assert np.all(np.abs(ray) < SIDE_WALL_Y / np.sin(bearings) / np.tan(bearings) * math.radians(0.11) + 1e-3)


def test_the_range_gate_removes_the_nearest_noisy_pixel_bias() -> None:
    # A wall 1.5 m ahead with the Astra-like axial noise the plugin assumes: the nearest of a slot's
    # ~60 noisy pixels lies about 2.4 sigma short; the mean of those within 5 sigma of it does not.
    clean = render_depth(Scene(boxes=[Box((1.5, -1.0, 0.0), (1.8, 1.0, 1.0))], floor=False))
    a, b = 0.0012, 0.0019
    rng = np.random.default_rng(7)
    z = clean.depth.astype(np.float64)
    noisy = (z + rng.standard_normal(z.shape) * (a + b * (z - 0.4) ** 2)).astype(np.float32)
    image = DepthImage(clean.header, noisy, clean.intrinsics, clean.range_min, clean.range_max)
    sigma = a + b * 1.1**2
    errors = {}
    for gate in (0.0, 5.0):
        scan = make(PseudoLaserGeometric, {"slot_sampling": "ray", "gate_sigmas": gate, "depth_sigma": [a, b]}).convert(image)
        ok = scan.valid_mask & (np.abs(scan.angles) < math.radians(20))
        errors[gate] = scan.ranges[ok] - 1.5 / np.cos(scan.angles[ok])
    assert errors[0.0].mean() < -1.8 * sigma
    assert abs(errors[5.0].mean()) < 0.2 * sigma


def test_registration_scan_is_ray_and_gate_while_the_obstacle_scan_keeps_the_nearest_pixel() -> None:
    # One pass gives both: the obstacle scan exactly as without the option, and a second scan, in
    # its own frame, exactly the ray-sampled gated one (the same noisy wall as above, plus the
    # grazing side wall where ray and nearest differ most).
    clean = render_depth(Scene(boxes=[Box((1.5, -1.0, 0.0), (1.8, 1.0, 1.0)),
                                      Box((0.5, SIDE_WALL_Y, 0.0), (6.0, 0.6, 1.0))], floor=False))
    rng = np.random.default_rng(3)
    z = clean.depth.astype(np.float64)
    noisy = (z + rng.standard_normal(z.shape) * (0.0012 + 0.0019 * (z - 0.4) ** 2)).astype(np.float32)
    image = DepthImage(clean.header, noisy, clean.intrinsics, clean.range_min, clean.range_max)
    plain = make(PseudoLaserGeometric, {"registration_scan": False}).convert(image)
    sharp = make(PseudoLaserGeometric, {"slot_sampling": "ray", "gate_sigmas": 5.0}).convert(image)
    both = make(PseudoLaserGeometric)  # registration_scan: true, the default
    out = both.process(image)
    assert [s.header.frame_id for s in out] == [PSEUDO_FRAME, PSEUDO_FRAME + "_registration"]
    np.testing.assert_array_equal(out[0].ranges, plain.ranges)
    np.testing.assert_array_equal(out[1].ranges, sharp.ranges)
    assert out[1].header.stamp == out[0].header.stamp
    differs = np.isfinite(plain.ranges) & (np.abs(plain.ranges - sharp.ranges) > 1e-4)
    assert differs.sum() > 50  # the two really are different scans
    # without the option there is one scan per frame
    assert len(make(PseudoLaserGeometric, {"registration_scan": False}).process(image)) == 1
