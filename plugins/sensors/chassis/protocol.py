"""Chassis controller protocol, version 1: framing, CRC, message layouts. Codec only, no transport.

Frame (both directions), little-endian::

    AA 55 | len (u8) | type (u8) | payload (len bytes) | crc16 (u16 LE)

``crc16`` is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection) over ``len``, ``type``
and the payload. ``len`` <= 64. Host -> board types are below 0x80, board -> host types have bit 7
set. A receiver drops bytes until ``AA 55``, waits for the whole frame, and drops one byte and
searches again when the CRC or length is wrong, so it resynchronises on the next valid frame.

Host -> board: SET_SPEED 0x01 (i16 left, i16 right, mm/s at the track; feeds the watchdog),
STOP 0x02, GET_INFO 0x03, SET_WATCHDOG 0x04 (u16 ms, 50..5000), RESET_ENCODERS 0x05,
SET_STREAM 0x06 (u8 status rate in Hz, 0 = off).

Board -> host: STATUS 0x81 (u32 board ms, i32 left ticks, i32 right ticks, i16 left mm/s,
i16 right mm/s, u8 flags, u16 battery mV; 19 bytes), INFO 0x83 (u8 protocol version, u8 firmware
major, u8 firmware minor, u32 ticks per metre, u16 track width mm, u16 watchdog ms, u16 max speed
mm/s; 13 bytes), NACK 0x8F (u8 rejected type, u8 reason: 1 bad length, 2 unknown type, 3 out of range).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import NamedTuple

from trenchbot.core.errors import ProtocolError

SYNC = b"\xaa\x55"
MAX_PAYLOAD = 64
PROTOCOL_VERSION = 1

SET_SPEED = 0x01
STOP = 0x02
GET_INFO = 0x03
SET_WATCHDOG = 0x04
RESET_ENCODERS = 0x05
SET_STREAM = 0x06
STATUS = 0x81
INFO = 0x83
NACK = 0x8F

FLAG_WATCHDOG = 0x01  # tracks stopped because no SET_SPEED arrived within the watchdog time
FLAG_ESTOP = 0x02  # emergency-stop button pressed
FLAG_MOTOR_FAULT = 0x04
FLAG_ENCODERS_RESET = 0x08

NACK_BAD_LENGTH = 1
NACK_UNKNOWN_TYPE = 2
NACK_OUT_OF_RANGE = 3

PAYLOAD_SIZES = {SET_SPEED: 4, STOP: 0, GET_INFO: 0, SET_WATCHDOG: 2, RESET_ENCODERS: 0, SET_STREAM: 1,
                 STATUS: 19, INFO: 13, NACK: 2}


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode_frame(kind: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((len(payload), kind)) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt(body))


class Frame(NamedTuple):
    kind: int
    payload: bytes


class FrameDecoder:
    """Byte stream -> frames; never raises, resynchronises (counts ``dropped_bytes`` and ``bad_crc``)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.dropped_bytes = 0
        self.bad_crc = 0

    def feed(self, data: bytes) -> list[Frame]:
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf[-1:] == b"\xaa" else 0
                self.dropped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.dropped_bytes += start
                del buf[:start]
            if len(buf) < 4:
                break
            size = buf[2]
            if size > MAX_PAYLOAD:
                self.dropped_bytes += 1
                del buf[:1]
                continue
            total = 4 + size + 2
            if len(buf) < total:
                break
            body = bytes(buf[2 : 4 + size])
            (crc,) = struct.unpack_from("<H", buf, 4 + size)
            if crc != crc16_ccitt(body):
                self.bad_crc += 1
                self.dropped_bytes += 1
                del buf[:1]
                continue
            out.append(Frame(buf[3], bytes(buf[4 : 4 + size])))
            del buf[:total]
        return out


def _check(frame: Frame, kind: int, name: str) -> None:
    if frame.kind != kind:
        raise ProtocolError(f"chassis: expected {name} (0x{kind:02X}), got type 0x{frame.kind:02X}")
    if len(frame.payload) != PAYLOAD_SIZES[kind]:
        raise ProtocolError(f"chassis {name}: payload of {len(frame.payload)} bytes, expected {PAYLOAD_SIZES[kind]}")


# --------------------------------------------------------------------------- host -> board


def set_speed(left_mm_s: int, right_mm_s: int) -> bytes:
    lo, hi = -32768, 32767
    return encode_frame(SET_SPEED, struct.pack("<hh", max(lo, min(hi, left_mm_s)), max(lo, min(hi, right_mm_s))))


def decode_set_speed(frame: Frame) -> tuple[int, int]:
    _check(frame, SET_SPEED, "SET_SPEED")
    left, right = struct.unpack("<hh", frame.payload)
    return int(left), int(right)


def stop() -> bytes:
    return encode_frame(STOP)


def get_info() -> bytes:
    return encode_frame(GET_INFO)


def set_watchdog(ms: int) -> bytes:
    if not 50 <= ms <= 5000:
        raise ValueError(f"watchdog must be 50..5000 ms, got {ms}")
    return encode_frame(SET_WATCHDOG, struct.pack("<H", ms))


def reset_encoders() -> bytes:
    return encode_frame(RESET_ENCODERS)


def set_stream(rate_hz: int) -> bytes:
    if not 0 <= rate_hz <= 200:
        raise ValueError(f"status rate must be 0..200 Hz, got {rate_hz}")
    return encode_frame(SET_STREAM, bytes((rate_hz,)))


# --------------------------------------------------------------------------- board -> host


@dataclass(frozen=True, slots=True)
class Status:
    board_ms: int
    left_ticks: int
    right_ticks: int
    left_mm_s: int
    right_mm_s: int
    flags: int
    battery_mv: int

    def encode(self) -> bytes:
        return encode_frame(
            STATUS,
            struct.pack("<IiihhBH", self.board_ms & 0xFFFFFFFF, self.left_ticks, self.right_ticks,
                        self.left_mm_s, self.right_mm_s, self.flags, self.battery_mv),
        )

    @property
    def watchdog_stopped(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG)

    def as_json(self) -> dict[str, object]:
        return {
            "board_ms": self.board_ms, "left_ticks": self.left_ticks, "right_ticks": self.right_ticks,
            "left_mm_s": self.left_mm_s, "right_mm_s": self.right_mm_s, "flags": self.flags,
            "watchdog_stopped": self.watchdog_stopped, "estop": bool(self.flags & FLAG_ESTOP),
            "motor_fault": bool(self.flags & FLAG_MOTOR_FAULT), "battery_v": self.battery_mv / 1000.0,
        }


def decode_status(frame: Frame) -> Status:
    _check(frame, STATUS, "STATUS")
    return Status(*struct.unpack("<IiihhBH", frame.payload))


@dataclass(frozen=True, slots=True)
class Info:
    protocol: int
    firmware_major: int
    firmware_minor: int
    ticks_per_m: int
    track_width_mm: int
    watchdog_ms: int
    max_speed_mm_s: int

    def encode(self) -> bytes:
        return encode_frame(
            INFO,
            struct.pack("<BBBIHHH", self.protocol, self.firmware_major, self.firmware_minor, self.ticks_per_m,
                        self.track_width_mm, self.watchdog_ms, self.max_speed_mm_s),
        )

    def as_json(self) -> dict[str, object]:
        return {
            "protocol": self.protocol, "firmware": f"{self.firmware_major}.{self.firmware_minor}",
            "ticks_per_m": self.ticks_per_m, "track_width_m": self.track_width_mm / 1000.0,
            "watchdog_ms": self.watchdog_ms, "max_speed_m_s": self.max_speed_mm_s / 1000.0,
        }


def decode_info(frame: Frame) -> Info:
    _check(frame, INFO, "INFO")
    info = Info(*struct.unpack("<BBBIHHH", frame.payload))
    if info.ticks_per_m == 0:
        raise ProtocolError("chassis INFO: ticks per metre is 0")
    return info


def nack(rejected: int, reason: int) -> bytes:
    return encode_frame(NACK, bytes((rejected & 0xFF, reason & 0xFF)))


def decode_nack(frame: Frame) -> tuple[int, int]:
    _check(frame, NACK, "NACK")
    return frame.payload[0], frame.payload[1]
