"""Modbus RTU framing (Modbus over Serial Line v1.02): CRC-16/MODBUS, requests, responses, exceptions.

The slave side (used by the fake board) parses requests from a byte stream: it resynchronises by
dropping one byte when a frame's CRC is wrong (and the fake also drops its buffer after a silence,
the t3.5 rule). Supported: 0x03 read holding, 0x04 read input, 0x06 write single register.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

READ_HOLDING = 0x03
READ_INPUT = 0x04
WRITE_SINGLE = 0x06
WRITE_MULTIPLE = 0x10

EXC_ILLEGAL_FUNCTION = 0x01
EXC_ILLEGAL_ADDRESS = 0x02
EXC_ILLEGAL_VALUE = 0x03
MAX_READ = 125


def crc16_modbus(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    return body + struct.pack("<H", crc16_modbus(body))


class Request(NamedTuple):
    slave: int
    function: int
    address: int
    value: int  # register count for reads, the value for a single write
    data: bytes = b""


def encode_read(slave: int, function: int, address: int, count: int) -> bytes:
    return with_crc(struct.pack(">BBHH", slave, function, address, count))


def encode_write_single(slave: int, address: int, value: int) -> bytes:
    return with_crc(struct.pack(">BBHH", slave, WRITE_SINGLE, address, value))


def encode_read_response(slave: int, function: int, values: list[int]) -> bytes:
    return with_crc(struct.pack(">BBB", slave, function, 2 * len(values)) + struct.pack(f">{len(values)}H", *values))


def encode_exception(slave: int, function: int, code: int) -> bytes:
    return with_crc(bytes((slave, function | 0x80, code)))


class RequestDecoder:
    """Slave side: byte stream -> requests; never raises; bad CRC or unknown function -> drop a byte."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.dropped_bytes = 0
        self.bad_crc = 0

    def clear(self) -> None:
        self.dropped_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Request]:
        buf = self._buf
        buf += data
        out: list[Request] = []
        while len(buf) >= 4:
            function = buf[1]
            if function in (READ_HOLDING, READ_INPUT, WRITE_SINGLE):
                size = 8
            elif function == WRITE_MULTIPLE:
                if len(buf) < 7:
                    break
                size = 9 + buf[6]
            else:
                size = 4  # unknown function: the shortest frame (addr fc crc) if its CRC holds
            if len(buf) < size:
                break
            frame = bytes(buf[:size])
            if crc16_modbus(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
                self.bad_crc += 1
                self.dropped_bytes += 1
                del buf[:1]
                continue
            del buf[:size]
            if function == WRITE_MULTIPLE:
                address, count = struct.unpack(">HH", frame[2:6])
                out.append(Request(frame[0], function, address, count, frame[7:-2]))
            elif size == 8:
                address, value = struct.unpack(">HH", frame[2:6])
                out.append(Request(frame[0], function, address, value))
            else:
                out.append(Request(frame[0], function, 0, 0))
        return out
