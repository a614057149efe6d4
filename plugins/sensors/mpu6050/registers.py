"""MPU6050 register map, scale factors and sample decoding (hardware.md 2.1). All data registers are big-endian."""

from __future__ import annotations

import struct
from typing import NamedTuple

from trenchbot.core.errors import ConfigError, ProtocolError

ADDRESS_AD0_LOW = 0x68
ADDRESS_AD0_HIGH = 0x69

SMPLRT_DIV = 0x19
CONFIG = 0x1A
GYRO_CONFIG = 0x1B
ACCEL_CONFIG = 0x1C
FIFO_EN = 0x23
INT_ENABLE = 0x38
INT_STATUS = 0x3A
ACCEL_XOUT_H = 0x3B
TEMP_OUT_H = 0x41
GYRO_XOUT_H = 0x43
SIGNAL_PATH_RESET = 0x68
USER_CTRL = 0x6A
PWR_MGMT_1 = 0x6B
PWR_MGMT_2 = 0x6C
FIFO_COUNTH = 0x72
FIFO_R_W = 0x74
WHO_AM_I = 0x75

PWR_DEVICE_RESET = 0x80
PWR_SLEEP = 0x40
CLKSEL_PLL_XGYRO = 0x01
USER_FIFO_EN = 0x40
USER_FIFO_RESET = 0x04
FIFO_EN_ACCEL_GYRO = 0x78  # XG, YG, ZG, ACCEL: 12 bytes per sample
INT_DATA_RDY = 0x01
INT_FIFO_OFLOW = 0x10

FIFO_SIZE = 1024
FIFO_SAMPLE_SIZE = 12
BURST_SIZE = 14
I2C_BLOCK_MAX = 32
FIFO_CHUNK = 24  # <= 32 bytes per SMBus block read, a whole number of 12-byte samples

WHO_AM_I_GENUINE = 0x68
#: values reported by clone chips (ElectronicCats/mpu6050#21, i2cdevlib#478, #636, adafruit#47)
WHO_AM_I_CLONES = (0x70, 0x72, 0x98)

GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
GYRO_FS_CODE = {250: 0, 500: 1, 1000: 2, 2000: 3}
ACCEL_FS_CODE = {2: 0, 4: 1, 8: 2, 16: 3}

GRAVITY = 9.80665


def gyro_config_byte(range_dps: int) -> int:
    try:
        return GYRO_FS_CODE[range_dps] << 3
    except KeyError:
        raise ConfigError(f"gyro range must be one of {sorted(GYRO_FS_CODE)} deg/s, got {range_dps}") from None


def accel_config_byte(range_g: int) -> int:
    try:
        return ACCEL_FS_CODE[range_g] << 3
    except KeyError:
        raise ConfigError(f"accelerometer range must be one of {sorted(ACCEL_FS_CODE)} g, got {range_g}") from None


def gyro_output_rate(dlpf_cfg: int) -> float:
    """8 kHz with the DLPF off (0 or 7), else 1 kHz."""
    return 8000.0 if dlpf_cfg in (0, 7) else 1000.0


def sample_rate_divider(rate_hz: float, dlpf_cfg: int) -> int:
    """SMPLRT_DIV for ``rate_hz``: Sample Rate = Gyro Output Rate / (1 + SMPLRT_DIV). 200 Hz, DLPF 3 -> 4."""
    base = gyro_output_rate(dlpf_cfg)
    div = round(base / rate_hz) - 1
    if not 0 <= div <= 255 or abs(base / (1 + div) - rate_hz) > 1e-6 * rate_hz:
        raise ConfigError(
            f"{rate_hz:g} Hz is not {base:g} Hz / (1 + n) for n in 0..255 (DLPF_CFG {dlpf_cfg})", key_path="rate_hz"
        )
    return div


class RawSample(NamedTuple):
    """Raw register counts (int16). ``temp`` is None for FIFO samples (temperature not in the FIFO)."""

    ax: int
    ay: int
    az: int
    temp: int | None
    gx: int
    gy: int
    gz: int


def decode_burst(data: bytes) -> RawSample:
    """The 14-byte burst from ACCEL_XOUT_H: accel xyz, temperature, gyro xyz."""
    if len(data) != BURST_SIZE:
        raise ProtocolError(f"MPU6050 burst read returned {len(data)} bytes, expected {BURST_SIZE}")
    ax, ay, az, t, gx, gy, gz = struct.unpack(">hhhhhhh", data)
    return RawSample(ax, ay, az, t, gx, gy, gz)


def encode_burst(sample: RawSample) -> bytes:
    return struct.pack(">hhhhhhh", sample.ax, sample.ay, sample.az, sample.temp or 0, sample.gx, sample.gy, sample.gz)


def decode_fifo_sample(data: bytes) -> RawSample:
    if len(data) != FIFO_SAMPLE_SIZE:
        raise ProtocolError(f"MPU6050 FIFO sample must be {FIFO_SAMPLE_SIZE} bytes, got {len(data)}")
    ax, ay, az, gx, gy, gz = struct.unpack(">hhhhhh", data)
    return RawSample(ax, ay, az, None, gx, gy, gz)


def encode_fifo_sample(sample: RawSample) -> bytes:
    return struct.pack(">hhhhhh", sample.ax, sample.ay, sample.az, sample.gx, sample.gy, sample.gz)


def temperature_c(raw: int) -> float:
    """Register map rev 4.2 p. 30: degrees C = raw / 340 + 36.53."""
    return raw / 340.0 + 36.53
