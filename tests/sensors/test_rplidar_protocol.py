"""RPLIDAR codec against the byte layouts verified in hardware.md 1.2-1.6, and the scan conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from trenchbot.core.errors import ProtocolError
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.revolution import Revolution, RevolutionAssembler, revolution_to_scan


@pytest.mark.parametrize(
    ("request_bytes", "expected"),
    [
        (p.encode_request(p.CMD_STOP), "a5 25"),
        (p.encode_request(p.CMD_RESET), "a5 40"),
        (p.encode_request(p.CMD_SCAN), "a5 20"),
        (p.encode_request(p.CMD_GET_INFO), "a5 50"),
        (p.encode_request(p.CMD_GET_HEALTH), "a5 52"),
        (p.express_scan_request(0), "a5 82 05 00 00 00 00 00 22"),
        (p.motor_pwm_request(660), "a5 f0 02 94 02 c1"),
        (p.motor_pwm_request(0), "a5 f0 02 00 00 57"),
        (p.encode_request(p.CMD_GET_ACC_BOARD_FLAG, b"\0\0\0\0"), "a5 ff 04 00 00 00 00 5e"),
        (p.encode_request(p.CMD_GET_LIDAR_CONF, bytes.fromhex("70000000")), "a5 84 04 70 00 00 00 55"),
    ],
)
def test_requests_match_the_verified_bytes(request_bytes: bytes, expected: str) -> None:
    assert request_bytes.hex(" ") == expected


@pytest.mark.parametrize(
    ("descriptor", "expected"),
    [
        (p.DESCRIPTOR_INFO, "a5 5a 14 00 00 00 04"),
        (p.DESCRIPTOR_HEALTH, "a5 5a 03 00 00 00 06"),
        (p.DESCRIPTOR_SCAN, "a5 5a 05 00 00 40 81"),
        (p.DESCRIPTOR_EXPRESS, "a5 5a 54 00 00 40 82"),
        (p.DESCRIPTOR_SAMPLE_RATE, "a5 5a 04 00 00 00 15"),
        (p.DESCRIPTOR_ACC_BOARD_FLAG, "a5 5a 04 00 00 00 ff"),
    ],
)
def test_descriptors_round_trip(descriptor: p.Descriptor, expected: str) -> None:
    assert descriptor.encode().hex(" ") == expected
    assert p.decode_descriptor(bytes.fromhex(expected)) == descriptor


def test_bad_descriptors_are_protocol_errors() -> None:
    with pytest.raises(ProtocolError, match="a5 5a"):
        p.decode_descriptor(bytes.fromhex("a5 00 14 00 00 00 04"))
    with pytest.raises(ProtocolError, match="7 bytes"):
        p.decode_descriptor(b"\xa5\x5a")
    with pytest.raises(ProtocolError, match="expected type 0x04"):
        p.expect_descriptor(p.DESCRIPTOR_HEALTH, p.DESCRIPTOR_INFO, "GET_INFO")


def test_device_info_and_health_decode_little_endian() -> None:
    info = p.decode_device_info(bytes.fromhex("281d0102") + bytes(range(16)))
    assert (info.model, info.firmware, info.hardware, info.series) == (0x28, "1.29", 2, "A2")
    assert info.native_baudrate == 115200
    assert p.DeviceInfo(0x28, 1, 29, 6, bytes(16)).native_baudrate == 256000
    health = p.decode_health(bytes.fromhex("02 34 12"))
    assert (health.status, health.error_code) == (2, 0x1234)  # LE, unlike PyPI rplidar 0.9.2
    with pytest.raises(ProtocolError):
        p.decode_health(bytes.fromhex("07 00 00"))
    with pytest.raises(ProtocolError):
        p.decode_device_info(b"\x28")


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ((True, 15, 0, 4000), "3d 01 00 a0 0f"),  # q=15, 0 deg, 1000 mm, S=1
        ((False, 47, round(123.453125 * 64), round(2500.25 * 4)), "be bb 3d 11 27"),
        ((False, 63, round(359.984375 * 64), round(16383.75 * 4)), "fe ff b3 ff ff"),
    ],
)
def test_standard_nodes_match_the_verified_round_trips(fields: tuple[bool, int, int, int], expected: str) -> None:
    data = p.encode_node(*fields)
    assert data.hex(" ") == expected
    m = p.decode_node(data)
    assert (m.start, m.quality, m.angle_deg, m.distance_mm) == (fields[0], fields[1], fields[2] / 64, fields[3] / 4)


def test_node_decoder_skips_bytes_that_fail_the_check_bits() -> None:
    good = p.encode_node(True, 15, 0, 4000) + p.encode_node(False, 20, 640, 800)
    decoder = p.NodeDecoder()
    out = decoder.feed(b"\x00\x03" + good[:3]) + decoder.feed(good[3:])
    assert [(m.angle_deg, m.distance_mm) for m in out] == [(0.0, 1000.0)]  # the last waits for its successor
    out += decoder.flush()
    assert [(m.angle_deg, m.distance_mm) for m in out] == [(0.0, 1000.0), (10.0, 200.0)]
    assert decoder.dropped_bytes == 2
    with pytest.raises(ProtocolError, match="S and !S"):
        p.decode_node(b"\x00\x01\x00\x00\x00")


def test_express_capsules_interpolate_against_the_next_start_angle() -> None:
    """hardware.md 1.6: capsules at 10 and 26 degrees give samples at 10.0, 10.5, ... 25.5 degrees."""
    c1 = p.encode_capsule(10 * 64, list(range(100, 132)), start=True)
    c2 = p.encode_capsule(26 * 64, [0] * 32)
    assert len(c1) == p.CAPSULE_SIZE and c1[0] >> 4 == 0xA and c1[1] >> 4 == 0x5
    decoder = p.CapsuleDecoder()
    assert decoder.feed(c1) == []  # the first capsule needs the second
    out = decoder.feed(c2)
    assert [m.angle_deg for m in out] == [10.0 + 0.5 * k for k in range(32)]
    assert [m.distance_mm for m in out] == [float(d) for d in range(100, 132)]
    assert out[0].start and not out[1].start


def test_express_angle_difference_wraps_at_360() -> None:
    cap = p.decode_capsule(p.encode_capsule(350 * 64, [500] * 32))
    angles = [m.angle_deg for m in p.capsule_measurements(cap, 6 * 64)]
    assert angles[0] == 350.0 and angles[-1] == pytest.approx((350 + 15.5) % 360)


def test_capsule_with_a_bad_checksum_is_skipped_and_the_stream_resynchronises() -> None:
    caps = [p.encode_capsule(((10 + 16 * k) % 360) * 64, [1000 + k] * 32, start=k == 0) for k in range(4)]
    broken = bytearray(caps[1])
    broken[40] ^= 0xFF
    decoder = p.CapsuleDecoder()
    out = decoder.feed(caps[0] + bytes(broken) + caps[2] + caps[3])
    assert decoder.bad_checksums >= 1
    # capsule 0 is interpolated against capsule 2 (capsule 1 lost), then capsule 2 against 3
    assert [m.distance_mm for m in out] == [1000.0] * 32 + [1002.0] * 32
    with pytest.raises(ProtocolError, match="checksum"):
        p.decode_capsule(bytes(broken))


def test_request_decoder_ignores_bad_checksums_like_the_device() -> None:
    decoder = p.RequestDecoder()
    bad = bytearray(p.motor_pwm_request(660))
    bad[-1] ^= 1
    reqs = decoder.feed(b"\x00\x11" + bytes(bad) + p.encode_request(p.CMD_GET_HEALTH) + p.motor_pwm_request(300))
    assert [(r.cmd, r.payload) for r in reqs] == [(p.CMD_GET_HEALTH, b""), (p.CMD_SET_MOTOR_PWM, b"\x2c\x01")]
    assert decoder.bad_checksums == 1


def test_assembler_splits_on_start_flags_and_drops_the_partial_first_turn() -> None:
    ms = [p.Measurement(False, 1, 300.0, 10.0)] + [
        p.Measurement(k % 4 == 0, 1, (k % 4) * 90.0, 100.0 + k) for k in range(12)
    ]
    revs = RevolutionAssembler("start").feed(ms, 1.0)
    assert [list(r.distances_mm) for r in revs] == [[100, 101, 102, 103], [104, 105, 106, 107]]


def test_assembler_splits_express_streams_on_angle_wrap() -> None:
    angles = [5.0, 120.0, 240.0, 355.0, 3.0, 118.0, 250.0, 359.0, 1.0]
    ms = [p.Measurement(k == 0, 47, a, 1000.0) for k, a in enumerate(angles)]
    revs = RevolutionAssembler("wrap").feed(ms, 0.0)
    assert [list(r.angles_deg) for r in revs] == [angles[:4], angles[4:8]]


def _rev(angles_deg: list[float], mm: list[float]) -> Revolution:
    return Revolution(np.array(angles_deg), np.array(mm), np.full(len(mm), 30), 0.0, 0.1)


def test_scan_is_counter_clockwise_in_720_slots_of_half_a_degree() -> None:
    # device 90 deg clockwise = the lidar's right = -90 deg in REP-103
    scan = revolution_to_scan(_rev([0.0, 90.0, 180.0, 270.0], [1000, 2000, 3000, 4000]), stamp=5.0, scan_time=0.1)
    assert scan.ranges.size == 720 and scan.angle_increment == pytest.approx(math.radians(0.5))
    assert scan.angle_min == pytest.approx(-math.pi) and scan.header.frame_id == "base_link"
    valid = scan.valid_mask
    got = {round(math.degrees(a)) % 360: float(r) for a, r in zip(scan.angles[valid], scan.ranges[valid], strict=True)}
    assert got == {0: pytest.approx(1.0), 270: pytest.approx(2.0), 180: pytest.approx(3.0), 90: pytest.approx(4.0)}
    assert np.count_nonzero(valid) == 4 and scan.intensities[valid].tolist() == [30.0] * 4


def test_scan_moves_into_base_link_with_the_mount_and_keeps_the_nearest_return() -> None:
    # lidar 0.1 m ahead of the base, turned 90 deg left: a return 1 m along the lidar's x is at (0.1, 1.0)
    scan = revolution_to_scan(
        _rev([0.0, 180.0], [1000, 0]), stamp=0.0, scan_time=0.1, mount_xy=(0.1, 0.0), mount_yaw=math.pi / 2
    )
    pts = scan.points()
    assert pts.shape == (1, 2)  # 0 mm is no return
    assert pts[0] == pytest.approx([0.1, 1.0], abs=0.01)
    # two returns in one 0.5 deg slot: the nearest is kept
    scan = revolution_to_scan(_rev([10.0, 10.2], [2000, 1500]), stamp=0.0, scan_time=0.1)
    assert np.count_nonzero(scan.valid_mask) == 1 and float(np.nanmin(scan.ranges)) == pytest.approx(1.5)


def test_nodes_cross_check_with_the_pypi_rplidar_decoder() -> None:
    rplidar = pytest.importorskip("rplidar")
    rng = np.random.default_rng(3)
    for _ in range(200):
        fields = (bool(rng.integers(0, 2)), int(rng.integers(0, 64)), int(rng.integers(0, 360 * 64)),
                  int(rng.integers(0, 1 << 16)))
        data = p.encode_node(*fields)
        m = p.decode_node(data)
        assert rplidar._process_scan(data) == (m.start, m.quality, m.angle_deg, m.distance_mm)
