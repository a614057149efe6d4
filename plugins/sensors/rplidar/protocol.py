"""RPLIDAR A2 serial protocol, byte for byte (hardware.md 1.2-1.6). Pure functions and streaming decoders.

Both directions are here so the driver and the fake share one codec: requests (host -> lidar),
response descriptors, the single-response payloads (DEVINFO, DEVHEALTH, SAMPLE_RATE,
ACC_BOARD_FLAG), standard 5-byte scan nodes and legacy 84-byte express capsules.

Stream decoders never raise on bad input: they drop bytes until the next valid frame and count
what they dropped (``dropped_bytes``, ``bad_checksums``), as the SDK's unpackers do. Functions that
decode one fixed-size payload raise :class:`~trenchbot.core.errors.ProtocolError`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import NamedTuple

from trenchbot.core.errors import ProtocolError

SYNC = 0xA5
SYNC2 = 0x5A

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_EXPRESS_SCAN = 0x82
CMD_GET_LIDAR_CONF = 0x84
CMD_SET_MOTOR_PWM = 0xF0
CMD_GET_ACC_BOARD_FLAG = 0xFF
CMDFLAG_HAS_PAYLOAD = 0x80

ANS_DEVINFO = 0x04
ANS_DEVHEALTH = 0x06
ANS_SAMPLE_RATE = 0x15
ANS_MEASUREMENT = 0x81
ANS_CAPSULED = 0x82
ANS_ACC_BOARD_FLAG = 0xFF

SEND_MODE_SINGLE = 0
SEND_MODE_LOOP = 1

STATUS_OK = 0
STATUS_WARNING = 1
STATUS_ERROR = 2
STATUS_NAMES = {STATUS_OK: "good", STATUS_WARNING: "warning", STATUS_ERROR: "error (protection stop)"}

DEFAULT_MOTOR_PWM = 660
MAX_MOTOR_PWM = 1023
NODE_SIZE = 5
CAPSULE_SIZE = 84
CAPSULE_CABINS = 16
CAPSULE_SAMPLES = 32
DESCRIPTOR_SIZE = 7
#: the quality the SDK gives express samples with a distance (0x2F << 2 on its 0..252 scale)
EXPRESS_QUALITY = 0x2F


# --------------------------------------------------------------------------- requests


def xor_checksum(data: bytes) -> int:
    value = 0
    for byte in data:
        value ^= byte
    return value


def encode_request(cmd: int, payload: bytes = b"") -> bytes:
    """``A5 cmd`` or, for commands with bit 7 set, ``A5 cmd size payload checksum``."""
    if not 0 <= cmd <= 0xFF:
        raise ValueError(f"command byte out of range: {cmd}")
    if cmd & CMDFLAG_HAS_PAYLOAD:
        if len(payload) > 255:
            raise ValueError("payload longer than 255 bytes")
        head = bytes((SYNC, cmd, len(payload))) + payload
        return head + bytes((xor_checksum(head),))
    if payload:
        raise ValueError(f"command 0x{cmd:02X} takes no payload")
    return bytes((SYNC, cmd))


def motor_pwm_request(pwm: int) -> bytes:
    if not 0 <= pwm <= MAX_MOTOR_PWM:
        raise ValueError(f"motor PWM must be 0..{MAX_MOTOR_PWM}, got {pwm}")
    return encode_request(CMD_SET_MOTOR_PWM, struct.pack("<H", pwm))


def express_scan_request(working_mode: int = 0) -> bytes:
    """EXPRESS_SCAN, legacy capsules with ``working_mode = 0``: ``A5 82 05 00 00 00 00 00 22``."""
    return encode_request(CMD_EXPRESS_SCAN, struct.pack("<BHH", working_mode, 0, 0))


class Request(NamedTuple):
    cmd: int
    payload: bytes


class RequestDecoder:
    """The device's side: host bytes -> requests. Packets with a bad checksum are ignored, like the lidar does."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.dropped_bytes = 0
        self.bad_checksums = 0

    def feed(self, data: bytes) -> list[Request]:
        self._buf += data
        out: list[Request] = []
        buf = self._buf
        while buf:
            if buf[0] != SYNC:
                start = buf.find(SYNC)
                cut = len(buf) if start < 0 else start
                self.dropped_bytes += cut
                del buf[:cut]
                continue
            if len(buf) < 2:
                break
            cmd = buf[1]
            if not cmd & CMDFLAG_HAS_PAYLOAD:
                out.append(Request(cmd, b""))
                del buf[:2]
                continue
            if len(buf) < 3:
                break
            size = buf[2]
            total = 3 + size + 1
            if len(buf) < total:
                break
            if xor_checksum(bytes(buf[: total - 1])) != buf[total - 1]:
                self.bad_checksums += 1
                self.dropped_bytes += 1
                del buf[:1]
                continue
            out.append(Request(cmd, bytes(buf[3 : 3 + size])))
            del buf[:total]
        return out


# --------------------------------------------------------------------------- descriptors


@dataclass(frozen=True, slots=True)
class Descriptor:
    size: int
    send_mode: int
    data_type: int

    def encode(self) -> bytes:
        return bytes((SYNC, SYNC2)) + struct.pack("<IB", (self.size & 0x3FFFFFFF) | (self.send_mode << 30), self.data_type)


DESCRIPTOR_INFO = Descriptor(20, SEND_MODE_SINGLE, ANS_DEVINFO)
DESCRIPTOR_HEALTH = Descriptor(3, SEND_MODE_SINGLE, ANS_DEVHEALTH)
DESCRIPTOR_SAMPLE_RATE = Descriptor(4, SEND_MODE_SINGLE, ANS_SAMPLE_RATE)
DESCRIPTOR_ACC_BOARD_FLAG = Descriptor(4, SEND_MODE_SINGLE, ANS_ACC_BOARD_FLAG)
DESCRIPTOR_SCAN = Descriptor(NODE_SIZE, SEND_MODE_LOOP, ANS_MEASUREMENT)
DESCRIPTOR_EXPRESS = Descriptor(CAPSULE_SIZE, SEND_MODE_LOOP, ANS_CAPSULED)


def decode_descriptor(data: bytes) -> Descriptor:
    if len(data) != DESCRIPTOR_SIZE:
        raise ProtocolError(f"RPLIDAR descriptor must be {DESCRIPTOR_SIZE} bytes, got {len(data)}")
    if data[0] != SYNC or data[1] != SYNC2:
        raise ProtocolError(f"RPLIDAR descriptor starts with {data[:2].hex(' ')}, expected a5 5a")
    word, data_type = struct.unpack("<IB", data[2:])
    return Descriptor(word & 0x3FFFFFFF, word >> 30, data_type)


def expect_descriptor(descriptor: Descriptor, expected: Descriptor, what: str) -> None:
    if descriptor != expected:
        raise ProtocolError(
            f"RPLIDAR {what}: descriptor says type 0x{descriptor.data_type:02X}, {descriptor.size} bytes, "
            f"mode {descriptor.send_mode}; expected type 0x{expected.data_type:02X}, {expected.size} bytes, "
            f"mode {expected.send_mode}"
        )


# --------------------------------------------------------------------------- single responses


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial_number: bytes

    @property
    def firmware(self) -> str:
        return f"{self.firmware_major}.{self.firmware_minor:02d}"

    @property
    def series(self) -> str:
        major = self.model >> 4
        return f"A{major}" if 1 <= major <= 3 else f"model-major-{major}"

    @property
    def native_baudrate(self) -> int:
        """The SDK's ``_getNativeBaudRate``: 256000 for A1-A3 with hardware >= 6, else 115200."""
        return 256000 if 1 <= (self.model >> 4) <= 3 and self.hardware >= 6 else 115200

    def encode(self) -> bytes:
        if len(self.serial_number) != 16:
            raise ValueError("serial number must be 16 bytes")
        return struct.pack("<BBBB", self.model, self.firmware_minor, self.firmware_major, self.hardware) + self.serial_number

    def as_json(self) -> dict[str, object]:
        return {
            "model": f"0x{self.model:02X}",
            "series": self.series,
            "firmware": self.firmware,
            "hardware": self.hardware,
            "serial_number": self.serial_number.hex().upper(),
        }


def decode_device_info(data: bytes) -> DeviceInfo:
    if len(data) != 20:
        raise ProtocolError(f"RPLIDAR DEVINFO must be 20 bytes, got {len(data)}")
    model, minor, major, hardware = struct.unpack("<BBBB", data[:4])
    return DeviceInfo(model, major, minor, hardware, bytes(data[4:]))


@dataclass(frozen=True, slots=True)
class Health:
    status: int
    error_code: int

    @property
    def name(self) -> str:
        return STATUS_NAMES.get(self.status, f"unknown status {self.status}")

    def encode(self) -> bytes:
        return struct.pack("<BH", self.status, self.error_code)

    def as_json(self) -> dict[str, object]:
        return {"status": self.name, "status_code": self.status, "error_code": self.error_code}


def decode_health(data: bytes) -> Health:
    if len(data) != 3:
        raise ProtocolError(f"RPLIDAR DEVHEALTH must be 3 bytes, got {len(data)}")
    status, code = struct.unpack("<BH", data)  # error_code is little-endian (PyPI rplidar 0.9.2 swaps it)
    if status > STATUS_ERROR:
        raise ProtocolError(f"RPLIDAR DEVHEALTH status {status} is not 0, 1 or 2")
    return Health(status, code)


def decode_sample_rate(data: bytes) -> tuple[int, int]:
    """(standard, express) sample durations in microseconds."""
    if len(data) != 4:
        raise ProtocolError(f"RPLIDAR SAMPLE_RATE must be 4 bytes, got {len(data)}")
    std, express = struct.unpack("<HH", data)
    return int(std), int(express)


def decode_acc_board_flag(data: bytes) -> int:
    if len(data) != 4:
        raise ProtocolError(f"RPLIDAR ACC_BOARD_FLAG must be 4 bytes, got {len(data)}")
    return int(struct.unpack("<I", data)[0])


# --------------------------------------------------------------------------- measurements


class Measurement(NamedTuple):
    """One sample in the device's own terms: clockwise degrees, millimetres (0 = no return)."""

    start: bool
    quality: int
    angle_deg: float
    distance_mm: float


def encode_node(start: bool, quality: int, angle_q6: int, distance_q2: int) -> bytes:
    """A standard scan node (hardware.md 1.5)."""
    if not (0 <= quality < 64 and 0 <= angle_q6 < 1 << 15 and 0 <= distance_q2 < 1 << 16):
        raise ValueError(f"node field out of range: q={quality} angle_q6={angle_q6} dist_q2={distance_q2}")
    sync = (quality << 2) | (0b01 if start else 0b10)
    return struct.pack("<BHH", sync, (angle_q6 << 1) | 1, distance_q2)


def decode_node(data: bytes) -> Measurement:
    """One 5-byte node; :class:`ProtocolError` when its S / !S or check bit is wrong."""
    if len(data) != NODE_SIZE:
        raise ProtocolError(f"RPLIDAR scan node must be 5 bytes, got {len(data)}")
    b0, b1 = data[0], data[1]
    if not ((b0 >> 1) ^ b0) & 1:
        raise ProtocolError(f"RPLIDAR scan node: S and !S bits agree (byte 0 = 0x{b0:02X})")
    if not b1 & 1:
        raise ProtocolError(f"RPLIDAR scan node: check bit clear (byte 1 = 0x{b1:02X})")
    angle_q6 = (data[2] << 7) | (b1 >> 1)
    dist_q2 = data[3] | (data[4] << 8)
    return Measurement(bool(b0 & 1), b0 >> 2, angle_q6 / 64.0, dist_q2 / 4.0)


#: the largest clockwise step between two consecutive standard nodes that is taken as real (degrees)
DEFAULT_MAX_STEP_DEG = 10.0
#: after this many bytes dropped in a row, the last node's angle no longer constrains the next one
DEFAULT_FORGET_AFTER_BYTES = 40
FULL_TURN_Q6 = 360 * 64


class NodeDecoder:
    """Stream of standard scan nodes -> measurements, resynchronising on every implausible node.

    The SDK's rules (``_waitScanData``): byte 0 must have S != !S and byte 1 the check bit, else the
    decoder drops a byte and looks again. Those are two bits per node, so a stray or corrupted byte
    passes them one time in four and a misaligned stream can run on for many nodes, faking start
    flags. On top of them a node is taken only when it is plausible:

    - the node after it (5 bytes on) also passes the check bits, so the node ended on a node
      boundary (a stray byte inside a node shifts the next one off it);
    - angles are below 360 degrees, and each node lies clockwise of the one before it by more than
      0 and at most ``max_step_deg``; this holds for the node that follows it and, while fewer than
      ``forget_after_bytes`` bytes have been dropped since the last node taken, for that node too;
    - a start flag only where the angle wraps (a small angle after a large one, or a small angle
      when there is no recent node): a start flag anywhere else is a corrupted node.

    A node that fails is treated like one that fails the check bits: one byte is dropped and the
    decoder looks again (``rejected`` counts these nodes, ``false_starts`` those with a start flag).
    Each node is returned once the 5 bytes after it have arrived; :meth:`flush` returns the last
    one at the end of a stream.
    """

    def __init__(
        self,
        *,
        max_step_deg: float = DEFAULT_MAX_STEP_DEG,
        forget_after_bytes: int = DEFAULT_FORGET_AFTER_BYTES,
    ) -> None:
        if not 0 < max_step_deg < 180:
            raise ValueError(f"max_step_deg must be in (0, 180), got {max_step_deg}")
        if forget_after_bytes < 0:
            raise ValueError(f"forget_after_bytes must be >= 0, got {forget_after_bytes}")
        self.max_step_q6 = round(max_step_deg * 64)
        self.forget_after_bytes = forget_after_bytes
        self._buf = bytearray()
        self._prev_q6 = -1  # angle of the last node taken, -1 when none
        self._since = 0  # bytes dropped since that node
        self.dropped_bytes = 0
        self.nodes = 0
        self.rejected = 0
        self.false_starts = 0

    def reset(self) -> None:
        """Forget buffered bytes and the last node (a new scan)."""
        self._buf.clear()
        self._prev_q6 = -1
        self._since = 0

    def _follows(self, b0: int, angle_q6: int) -> bool:
        """Whether a node (sync byte ``b0``, ``angle_q6``) may follow the last node taken."""
        prev = self._prev_q6
        if prev < 0 or self._since > self.forget_after_bytes:
            return not b0 & 1 or angle_q6 < self.max_step_q6
        return 0 < (angle_q6 - prev) % FULL_TURN_Q6 <= self.max_step_q6 and (not b0 & 1 or angle_q6 < prev)

    def _next_fits(self, buf: bytearray, j: int, angle_q6: int) -> bool:
        """Whether the bytes at ``j`` are a node that may come right after one at ``angle_q6``."""
        c0, c1 = buf[j], buf[j + 1]
        if not (((c0 >> 1) ^ c0) & 1 and c1 & 1):
            return False
        after = (buf[j + 2] << 7) | (c1 >> 1)
        return (after < FULL_TURN_Q6 and 0 < (after - angle_q6) % FULL_TURN_Q6 <= self.max_step_q6
                and (not c0 & 1 or after < angle_q6))

    def _damaged_next(self, buf: bytearray, i: int, angle_q6: int) -> bool:
        """For a node at ``i`` that follows the last one byte for byte but whose next node does not fit:
        True when the node is intact and a stray byte went into the node after it.

        A stray byte inside this node would put the next node, intact, one byte on (``i + 6``); a
        stray byte in the next node's first three bytes leaves no node there, and the node after
        that starts at ``i + 11``.
        """
        return not self._next_fits(buf, i + NODE_SIZE + 1, angle_q6) and self._next_fits(buf, i + 2 * NODE_SIZE + 1, angle_q6)

    def feed(self, data: bytes) -> list[Measurement]:
        buf = self._buf
        buf += data
        out: list[Measurement] = []
        i = 0
        n = len(buf)
        dropped = 0
        max_step = self.max_step_q6
        while n - i >= 2 * NODE_SIZE:
            b0 = buf[i]
            b1 = buf[i + 1]
            ok = bool(((b0 >> 1) ^ b0) & 1 and b1 & 1)
            if ok:
                angle = (buf[i + 2] << 7) | (b1 >> 1)
                prev = self._prev_q6
                if angle >= FULL_TURN_Q6:
                    ok = False
                elif prev >= 0 and self._since <= self.forget_after_bytes:  # _follows, inlined
                    ok = 0 < (angle - prev) % FULL_TURN_Q6 <= max_step and (not b0 & 1 or angle < prev)
                else:
                    ok = not b0 & 1 or angle < max_step
                c0 = buf[i + 5]
                c1 = buf[i + 6]
                after = (buf[i + 7] << 7) | (c1 >> 1)
                if ok and not (  # _next_fits, inlined
                    ((c0 >> 1) ^ c0) & 1 and c1 & 1 and after < FULL_TURN_Q6
                    and 0 < (after - angle) % FULL_TURN_Q6 <= max_step and (not c0 & 1 or after < angle)
                ):
                    if self._since == 0 and self._prev_q6 >= 0:
                        # it follows the last node byte for byte: the node after it may be the damaged one
                        if n - i < 3 * NODE_SIZE + 1:
                            break  # wait for the bytes that tell
                        ok = self._damaged_next(buf, i, angle)
                    else:
                        ok = False
                if not ok:
                    self.rejected += 1
                    if b0 & 1:
                        self.false_starts += 1
            if not ok:
                i += 1
                dropped += 1
                self._since += 1
                continue
            out.append(Measurement(bool(b0 & 1), b0 >> 2, angle / 64.0, (buf[i + 3] | (buf[i + 4] << 8)) / 4.0))
            self._prev_q6 = angle
            self._since = 0
            i += NODE_SIZE
        del buf[:i]
        self.dropped_bytes += dropped
        self.nodes += len(out)
        return out

    def flush(self) -> list[Measurement]:
        """At the end of a stream: the last buffered node if it passes the check bits and follows the
        last node taken (nothing comes after it to confirm it), then an empty buffer."""
        buf = self._buf
        out: list[Measurement] = []
        while len(buf) >= NODE_SIZE:
            b0, b1 = buf[0], buf[1]
            angle = (buf[2] << 7) | (b1 >> 1)
            if ((b0 >> 1) ^ b0) & 1 and b1 & 1 and angle < FULL_TURN_Q6 and self._follows(b0, angle):
                out.append(Measurement(bool(b0 & 1), b0 >> 2, angle / 64.0, (buf[3] | (buf[4] << 8)) / 4.0))
                self._prev_q6, self._since = angle, 0
                del buf[:NODE_SIZE]
            else:
                self.dropped_bytes += 1
                self._since += 1
                del buf[:1]
        self.dropped_bytes += len(buf)
        buf.clear()
        self.nodes += len(out)
        return out


def encode_capsule(start_angle_q6: int, distances_mm: list[int], *, start: bool = False) -> bytes:
    """A legacy express capsule with 32 distances (mm, < 16384) and every angle offset 0 (hardware.md 1.6)."""
    if len(distances_mm) != CAPSULE_SAMPLES:
        raise ValueError(f"a capsule holds {CAPSULE_SAMPLES} distances, got {len(distances_mm)}")
    if not 0 <= start_angle_q6 < 1 << 15:
        raise ValueError(f"start angle q6 out of range: {start_angle_q6}")
    body = bytearray(struct.pack("<H", start_angle_q6 | (0x8000 if start else 0)))
    for c in range(CAPSULE_CABINS):
        d1, d2 = distances_mm[2 * c], distances_mm[2 * c + 1]
        if not (0 <= d1 < 1 << 14 and 0 <= d2 < 1 << 14):
            raise ValueError("express distances must be 0..16383 mm")
        body += struct.pack("<HHB", d1 << 2, d2 << 2, 0)
    checksum = xor_checksum(bytes(body))
    return bytes((0xA0 | (checksum & 0x0F), 0x50 | (checksum >> 4))) + bytes(body)


class Capsule(NamedTuple):
    start: bool
    start_angle_q6: int
    distance_mm: tuple[int, ...]  # 32 values
    offset_q3: tuple[int, ...]  # 32 values (unsigned, as the SDK reads them)


def decode_capsule(data: bytes) -> Capsule:
    if len(data) != CAPSULE_SIZE:
        raise ProtocolError(f"RPLIDAR express capsule must be {CAPSULE_SIZE} bytes, got {len(data)}")
    if data[0] >> 4 != 0xA or data[1] >> 4 != 0x5:
        raise ProtocolError(f"RPLIDAR express capsule: bad sync nibbles {data[:2].hex(' ')}")
    checksum = (data[0] & 0x0F) | ((data[1] & 0x0F) << 4)
    if xor_checksum(data[2:]) != checksum:
        raise ProtocolError(f"RPLIDAR express capsule: checksum 0x{checksum:02X} != 0x{xor_checksum(data[2:]):02X}")
    word = data[2] | (data[3] << 8)
    distances: list[int] = []
    offsets: list[int] = []
    for c in range(CAPSULE_CABINS):
        d1, d2, off = struct.unpack_from("<HHB", data, 4 + 5 * c)
        distances += [d1 >> 2, d2 >> 2]
        offsets += [(off & 0x0F) | ((d1 & 3) << 4), (off >> 4) | ((d2 & 3) << 4)]
    return Capsule(bool(word & 0x8000), word & 0x7FFF, tuple(distances), tuple(offsets))


def capsule_measurements(capsule: Capsule, next_start_q6: int, *, first: bool = False) -> list[Measurement]:
    """The 32 samples of ``capsule``, which need the start angle of the capsule after it (hardware.md 1.6)."""
    diff = (next_start_q6 - capsule.start_angle_q6) % (360 * 64)
    base = capsule.start_angle_q6 / 64.0
    step = diff / 64.0 / CAPSULE_SAMPLES
    out = []
    for k in range(CAPSULE_SAMPLES):
        angle = (base + step * k - capsule.offset_q3[k] / 8.0) % 360.0
        dist = capsule.distance_mm[k]
        out.append(Measurement(first and k == 0, EXPRESS_QUALITY if dist else 0, angle, float(dist)))
    return out


class CapsuleDecoder:
    """Stream of express capsules -> measurements. Each capsule's samples appear when the next one arrives.

    A capsule with a bad checksum or sync is skipped one byte at a time until the next valid one;
    the capsule before a lost one is then interpolated against the next good one, as the SDK does.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._prev: Capsule | None = None
        self._prev_first = False
        self.dropped_bytes = 0
        self.bad_checksums = 0
        self.capsules = 0

    def feed(self, data: bytes) -> list[Measurement]:
        buf = self._buf
        buf += data
        out: list[Measurement] = []
        i = 0
        n = len(buf)
        while n - i >= CAPSULE_SIZE:
            if buf[i] >> 4 != 0xA or buf[i + 1] >> 4 != 0x5:
                i += 1
                self.dropped_bytes += 1
                continue
            try:
                capsule = decode_capsule(bytes(buf[i : i + CAPSULE_SIZE]))
            except ProtocolError:
                self.bad_checksums += 1
                self.dropped_bytes += 1
                i += 1
                continue
            i += CAPSULE_SIZE
            self.capsules += 1
            if capsule.start:
                self._prev = None  # a new scan: what came before cannot be interpolated across it
            if self._prev is not None:
                out += capsule_measurements(self._prev, capsule.start_angle_q6, first=self._prev_first)
            self._prev, self._prev_first = capsule, capsule.start
        del buf[:i]
        return out
