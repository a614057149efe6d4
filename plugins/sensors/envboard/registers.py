"""Register map of the trenchbot environmental board (Modbus RTU slave, default address 1, 9600 8N1).

Input registers (function 0x04, read-only), read in one transaction of ``INPUT_COUNT`` registers:

======  ===========  ======  =======  =====================================================
 addr    quantity     type    scale    notes
======  ===========  ======  =======  =====================================================
 0x00    CH4          u16     0.1      %LEL (catalytic bead / IR)
 0x01    CO           u16     0.1      ppm
 0x02    H2S          u16     0.1      ppm
 0x03    O2           u16     0.01     %vol
 0x04    temperature  i16     0.01     degrees C
 0x05    humidity     u16     0.01     %RH
 0x06    water level  u16     1        mm of standing water under the robot
 0x07    status       bits             b0..b6 fault of CH4, CO, H2S, O2, T, RH, water;
                                       b8 gas sensors warming up; b15 self-test failed
 0x08    sequence     u16              +1 per new measurement set (wraps)
======  ===========  ======  =======  =====================================================

Holding registers (function 0x03 read, 0x06 write): 0x100 slave address (1..247), 0x101 baud code
(0 = 9600, 1 = 19200, 2 = 38400, 3 = 115200), 0x102 averaging window (1..64 samples),
0x103 device id ``0x5445`` ("TE", read-only), 0x104 firmware version (major << 8 | minor, read-only).
"""

from __future__ import annotations

from typing import NamedTuple

from trenchbot.core.errors import ProtocolError

INPUT_BASE = 0x0000
INPUT_COUNT = 9
REG_CH4, REG_CO, REG_H2S, REG_O2, REG_TEMP, REG_RH, REG_WATER, REG_STATUS, REG_SEQ = range(INPUT_COUNT)

HOLD_ADDRESS = 0x100
HOLD_BAUD = 0x101
HOLD_AVERAGING = 0x102
HOLD_DEVICE_ID = 0x103
HOLD_FIRMWARE = 0x104
HOLD_BASE = HOLD_ADDRESS
HOLD_COUNT = 5
DEVICE_ID = 0x5445
BAUD_CODES = {0: 9600, 1: 19200, 2: 38400, 3: 115200}

CHANNELS = ("CH4", "CO", "H2S", "O2", "temperature", "humidity", "water")
STATUS_WARMING_UP = 1 << 8
STATUS_SELF_TEST_FAILED = 1 << 15


class EnvReading(NamedTuple):
    ch4_lel: float
    co_ppm: float
    h2s_ppm: float
    o2_vol: float
    temperature_c: float
    humidity_rh: float
    water_mm: float
    status: int
    sequence: int

    def faulty(self, channel: str) -> bool:
        return bool(self.status & (1 << CHANNELS.index(channel)))

    @property
    def warming_up(self) -> bool:
        return bool(self.status & STATUS_WARMING_UP)

    def as_json(self) -> dict[str, object]:
        return {
            "CH4_pct_LEL": self.ch4_lel, "CO_ppm": self.co_ppm, "H2S_ppm": self.h2s_ppm, "O2_pct_vol": self.o2_vol,
            "temperature_c": self.temperature_c, "humidity_pct": self.humidity_rh, "water_m": self.water_mm / 1000.0,
            "faults": [c for c in CHANNELS if self.faulty(c)], "warming_up": self.warming_up,
            "self_test_failed": bool(self.status & STATUS_SELF_TEST_FAILED), "sequence": self.sequence,
        }


def _signed(value: int) -> int:
    return value - 0x10000 if value >= 0x8000 else value


def decode_inputs(values: list[int]) -> EnvReading:
    """Input registers 0x00..0x08 -> engineering units. ProtocolError on a wrong count or impossible value."""
    if len(values) != INPUT_COUNT:
        raise ProtocolError(f"env board: {len(values)} input registers, expected {INPUT_COUNT}")
    if any(not 0 <= v <= 0xFFFF for v in values):
        raise ProtocolError("env board: register value outside 0..65535")
    reading = EnvReading(
        values[REG_CH4] / 10.0,
        values[REG_CO] / 10.0,
        values[REG_H2S] / 10.0,
        values[REG_O2] / 100.0,
        _signed(values[REG_TEMP]) / 100.0,
        values[REG_RH] / 100.0,
        float(values[REG_WATER]),
        values[REG_STATUS],
        values[REG_SEQ],
    )
    if reading.o2_vol > 100.0 or reading.humidity_rh > 100.0 or reading.ch4_lel > 100.0:
        raise ProtocolError(
            f"env board: impossible values (O2 {reading.o2_vol} %vol, RH {reading.humidity_rh} %, "
            f"CH4 {reading.ch4_lel} %LEL); wrong register map or slave?"
        )
    return reading


def encode_inputs(reading: EnvReading) -> list[int]:
    def u16(value: float, scale: float) -> int:
        return max(0, min(0xFFFF, round(value * scale)))

    return [
        u16(reading.ch4_lel, 10), u16(reading.co_ppm, 10), u16(reading.h2s_ppm, 10), u16(reading.o2_vol, 100),
        round(reading.temperature_c * 100) & 0xFFFF, u16(reading.humidity_rh, 100), u16(reading.water_mm, 1),
        reading.status & 0xFFFF, reading.sequence & 0xFFFF,
    ]
