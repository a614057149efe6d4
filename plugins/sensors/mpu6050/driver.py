"""MPU6050 driver: set-up for 200 Hz, 14-byte burst or FIFO reads, scale factors, gyro bias at rest.

:class:`Mpu6050` talks to anything with smbus2's methods (``smbus2.SMBus`` or
:class:`~trenchbot.plugins.sensors.mpu6050.fake.FakeMpu6050Bus`). :class:`Mpu6050Device` is the
``mpu6050`` device plugin: it opens ``/dev/i2c-N``, checks WHO_AM_I (a clone's value gives a
warning, not a refusal; hardware.md 2.3), configures the chip, calibrates the gyro bias while the
robot stands still, then reads on a thread and queues :class:`~trenchbot.core.messages.ImuSample`
(rad/s, m/s^2, frame ``imu``). FIFO mode reads in 24-byte chunks (<= 32, whole 12-byte samples)
and resets the FIFO on overflow or misalignment; burst mode polls the data registers at the rate.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from typing import Any, ClassVar, Literal, Protocol

import numpy as np
from pydantic import Field
from trenchbot.core.errors import DeviceDisconnected, DeviceError, DeviceNotFound, ProtocolError
from trenchbot.core.messages import Header, ImuSample
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.mpu6050 import registers as r
from trenchbot.plugins.sensors.threaded import ThreadedDevice

log = logging.getLogger("trenchbot.sensors.mpu6050")


class SMBusLike(Protocol):
    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...
    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...
    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...
    def close(self) -> None: ...


class Mpu6050:
    """One MPU6050 on a bus. Every bus failure becomes a :class:`DeviceError` naming bus and address."""

    def __init__(
        self,
        bus: SMBusLike,
        address: int = r.ADDRESS_AD0_LOW,
        *,
        gyro_range_dps: int = 500,
        accel_range_g: int = 4,
        dlpf_cfg: int = 3,
        rate_hz: float = 200.0,
        where: str = "I2C bus",
    ) -> None:
        self.bus = bus
        self.address = address
        self.where = where
        self.gyro_byte = r.gyro_config_byte(gyro_range_dps)
        self.accel_byte = r.accel_config_byte(accel_range_g)
        if not 0 <= dlpf_cfg <= 6:
            raise DeviceError(f"DLPF_CFG must be 0..6, got {dlpf_cfg}")
        self.dlpf_cfg = dlpf_cfg
        self.rate_hz = rate_hz
        self.divider = r.sample_rate_divider(rate_hz, dlpf_cfg)
        self.gyro_scale = math.radians(1.0) / r.GYRO_LSB_PER_DPS[gyro_range_dps]  # rad/s per LSB
        self.accel_scale = r.GRAVITY / r.ACCEL_LSB_PER_G[accel_range_g]  # m/s^2 per LSB
        self.gyro_bias = np.zeros(3)
        self.fifo_resets = 0
        self._fifo_carry = bytearray()

    # ------------------------------------------------------------------ bus access

    def _fail(self, action: str, exc: OSError) -> DeviceError:
        return DeviceDisconnected(
            f"MPU6050 at 0x{self.address:02X} on {self.where}: {action} failed: {exc.strerror or exc}"
        )

    def read_reg(self, reg: int) -> int:
        try:
            return int(self.bus.read_byte_data(self.address, reg))
        except OSError as exc:
            raise self._fail(f"reading register 0x{reg:02X}", exc) from None

    def write_reg(self, reg: int, value: int) -> None:
        try:
            self.bus.write_byte_data(self.address, reg, value)
        except OSError as exc:
            raise self._fail(f"writing register 0x{reg:02X}", exc) from None

    def read_block(self, reg: int, length: int) -> bytes:
        try:
            data = bytes(self.bus.read_i2c_block_data(self.address, reg, length))
        except OSError as exc:
            raise self._fail(f"block read of {length} bytes at 0x{reg:02X}", exc) from None
        except ValueError as exc:  # byte values out of range from a broken bus implementation
            raise ProtocolError(f"MPU6050 block read at 0x{reg:02X}: {exc}") from None
        if len(data) != length:
            raise ProtocolError(f"MPU6050 block read at 0x{reg:02X} returned {len(data)} of {length} bytes")
        return data

    # ------------------------------------------------------------------ set-up

    def who_am_i(self) -> int:
        return self.read_reg(r.WHO_AM_I)

    def setup(self, *, fifo: bool) -> None:
        """Reset, wake on the X-gyro PLL, DLPF, divider, ranges; optionally the FIFO (hardware.md 2.1)."""
        self.write_reg(r.PWR_MGMT_1, r.PWR_DEVICE_RESET)
        time.sleep(0.05)
        self.write_reg(r.PWR_MGMT_1, r.CLKSEL_PLL_XGYRO)
        self.write_reg(r.CONFIG, self.dlpf_cfg)
        self.write_reg(r.SMPLRT_DIV, self.divider)
        self.write_reg(r.GYRO_CONFIG, self.gyro_byte)
        self.write_reg(r.ACCEL_CONFIG, self.accel_byte)
        for reg, want in ((r.PWR_MGMT_1, r.CLKSEL_PLL_XGYRO), (r.GYRO_CONFIG, self.gyro_byte),
                          (r.ACCEL_CONFIG, self.accel_byte), (r.SMPLRT_DIV, self.divider)):
            got = self.read_reg(reg)
            if got != want:
                raise ProtocolError(
                    f"MPU6050 at 0x{self.address:02X} on {self.where}: register 0x{reg:02X} reads 0x{got:02X} "
                    f"after writing 0x{want:02X}"
                )
        if fifo:
            self.write_reg(r.USER_CTRL, r.USER_FIFO_RESET)
            self.write_reg(r.FIFO_EN, r.FIFO_EN_ACCEL_GYRO)
            self.write_reg(r.USER_CTRL, r.USER_FIFO_EN)
            self.write_reg(r.INT_ENABLE, r.INT_DATA_RDY)

    def reset_fifo(self) -> None:
        self.fifo_resets += 1
        self._fifo_carry.clear()
        self.write_reg(r.USER_CTRL, r.USER_FIFO_EN | r.USER_FIFO_RESET)
        self.read_reg(r.INT_STATUS)  # clear the overflow flag

    # ------------------------------------------------------------------ reading

    def scale(self, raw: r.RawSample) -> tuple[tuple[float, float, float], tuple[float, float, float], float | None]:
        a = (raw.ax * self.accel_scale, raw.ay * self.accel_scale, raw.az * self.accel_scale)
        g = (
            raw.gx * self.gyro_scale - self.gyro_bias[0],
            raw.gy * self.gyro_scale - self.gyro_bias[1],
            raw.gz * self.gyro_scale - self.gyro_bias[2],
        )
        t = r.temperature_c(raw.temp) if raw.temp is not None else None
        return a, (float(g[0]), float(g[1]), float(g[2])), t

    def read_burst(self) -> r.RawSample:
        """One consistent snapshot: a single 14-byte read from ACCEL_XOUT_H."""
        return r.decode_burst(self.read_block(r.ACCEL_XOUT_H, r.BURST_SIZE))

    def fifo_count(self) -> int:
        data = self.read_block(r.FIFO_COUNTH, 2)
        return (data[0] << 8) | data[1]

    def read_fifo(self, max_samples: int = 80) -> list[r.RawSample]:
        """Whole samples waiting in the FIFO; on overflow or a count that cannot be, reset and return []."""
        count = self.fifo_count()
        status = self.read_reg(r.INT_STATUS)
        if count >= r.FIFO_SIZE or status & r.INT_FIFO_OFLOW or count > r.FIFO_SIZE:
            self.reset_fifo()
            return []
        want = min(count // r.FIFO_SAMPLE_SIZE, max_samples) * r.FIFO_SAMPLE_SIZE
        data = bytearray()
        while len(data) < want:
            data += self.read_block(r.FIFO_R_W, min(r.FIFO_CHUNK, want - len(data)))
        return [decode_fifo(bytes(data[k : k + r.FIFO_SAMPLE_SIZE])) for k in range(0, len(data), r.FIFO_SAMPLE_SIZE)]

    def calibrate(self, samples: int, max_std_dps: float = 3.0) -> np.ndarray:
        """Mean gyro reading over ``samples`` burst reads at rest -> bias (rad/s). Raises if the robot moved."""
        period = 1.0 / self.rate_hz
        gyro = np.empty((samples, 3))
        for k in range(samples):
            raw = self.read_burst()
            gyro[k] = (raw.gx, raw.gy, raw.gz)
            time.sleep(period)
        gyro *= self.gyro_scale
        std = gyro.std(axis=0)
        if np.any(np.degrees(std) > max_std_dps):
            raise DeviceError(
                f"MPU6050 at 0x{self.address:02X}: gyro calibration needs the robot at rest, but the rate "
                f"varied by {np.degrees(std).max():.1f} deg/s (> {max_std_dps} deg/s); keep it still and retry"
            )
        self.gyro_bias = gyro.mean(axis=0)
        return self.gyro_bias


def decode_fifo(data: bytes) -> r.RawSample:
    return r.decode_fifo_sample(data)


def open_smbus(bus: int | str) -> Any:
    """``smbus2.SMBus`` for a bus number or a /dev/i2c-N path; DeviceNotFound naming it when absent."""
    import smbus2

    where = f"/dev/i2c-{bus}" if isinstance(bus, int) else bus
    try:
        return smbus2.SMBus(bus)
    except (OSError, ValueError) as exc:
        raise DeviceNotFound(f"cannot open I2C bus {where}: {getattr(exc, 'strerror', None) or exc}") from None


class Mpu6050Device(ThreadedDevice):
    """InvenSense MPU6050 on I2C (smbus2): 200 Hz accel + gyro as ImuSample, gyro bias calibrated at rest."""

    name: ClassVar[str] = "mpu6050"

    class Config(PluginConfig):
        bus: int | str = Field(1, description="I2C bus number (/dev/i2c-N) or device path")
        address: int = Field(r.ADDRESS_AD0_LOW, description="0x68 (AD0 low) or 0x69")
        rate_hz: float = Field(200.0, gt=0, description="sample rate: 1 kHz / (1 + SMPLRT_DIV)")
        dlpf_cfg: int = Field(3, ge=0, le=6, description="CONFIG DLPF_CFG: 3 = 44 Hz accel / 42 Hz gyro")
        gyro_range_dps: Literal[250, 500, 1000, 2000] = 500
        accel_range_g: Literal[2, 4, 8, 16] = 4
        read_mode: Literal["fifo", "burst"] = Field("fifo", description="FIFO (no lost samples) or burst polling")
        poll_s: float = Field(0.02, gt=0, description="FIFO read period")
        calibration_samples: int = Field(200, ge=0, description="burst reads at rest for the gyro bias (0 = off)")
        calibration_max_std_dps: float = Field(3.0, gt=0)
        who_am_i: list[int] = Field(default_factory=lambda: [r.WHO_AM_I_GENUINE], description="accepted WHO_AM_I")
        max_bus_errors: int = Field(20, ge=1, description="consecutive failed reads before the device is lost")
        frame_id: str = "imu"

    config: Config

    def open_bus(self) -> Any:
        return open_smbus(self.config.bus)

    @property
    def where(self) -> str:
        b = self.config.bus
        return f"/dev/i2c-{b}" if isinstance(b, int) else str(b)

    def on_configure(self) -> None:
        self._init_worker_state()
        c = self.config
        self.bus: Any = None
        self.bus = self.open_bus()
        self.chip = Mpu6050(
            self.bus, c.address, gyro_range_dps=c.gyro_range_dps, accel_range_g=c.accel_range_g,
            dlpf_cfg=c.dlpf_cfg, rate_hz=c.rate_hz, where=self.where,
        )
        try:
            who = self.chip.who_am_i()
        except DeviceError:
            raise DeviceNotFound(
                f"imu {self.instance_id!r}: no MPU6050 answers at address 0x{c.address:02X} on {self.where}"
            ) from None
        self.who_am_i_value = who
        if who not in c.who_am_i:
            clone = " (a known clone value)" if who in r.WHO_AM_I_CLONES else ""
            log.warning(
                "imu %r: WHO_AM_I at 0x%02X on %s is 0x%02X%s, expected %s; continuing (add it to who_am_i to silence)",
                self.instance_id, c.address, self.where, who, clone, ", ".join(f"0x{v:02X}" for v in c.who_am_i),
            )
            self.who_am_i_warning = True
        else:
            self.who_am_i_warning = False
        self.chip.setup(fifo=c.read_mode == "fifo")
        if c.calibration_samples:
            self.chip.calibrate(c.calibration_samples, c.calibration_max_std_dps)

    def on_activate(self) -> None:
        if self.config.read_mode == "fifo":
            self.chip.reset_fifo()
        self.start_worker()

    def on_close(self) -> None:
        self.stop_worker()
        bus = getattr(self, "bus", None)
        if bus is not None:
            with contextlib.suppress(OSError):
                bus.close()
            self.bus = None

    def _message(self, raw: r.RawSample, stamp: float) -> ImuSample:
        a, g, t = self.chip.scale(raw)
        return ImuSample(Header(stamp, self.config.frame_id), angular_velocity=g, linear_acceleration=a, temperature_c=t)

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        clock = self.context.clock
        period = 1.0 / c.rate_hz
        errors = 0
        last_stamp = -math.inf
        next_t = time.monotonic()
        while not stop.is_set():
            try:
                if c.read_mode == "fifo":
                    samples = self.chip.read_fifo()
                    now = clock.now()
                    for k, raw in enumerate(samples):
                        stamp = max(now - (len(samples) - 1 - k) * period, last_stamp + 1e-6)
                        self.publish(self._message(raw, stamp))
                        last_stamp = stamp
                    stop.wait(c.poll_s)
                else:
                    raw = self.chip.read_burst()
                    stamp = max(clock.now(), last_stamp + 1e-6)
                    self.publish(self._message(raw, stamp))
                    last_stamp = stamp
                    next_t += period
                    stop.wait(max(0.0, next_t - time.monotonic()))
                errors = 0
            except (DeviceDisconnected, ProtocolError) as exc:
                errors += 1
                if errors >= c.max_bus_errors:
                    raise DeviceDisconnected(
                        f"imu {self.instance_id!r}: {errors} failed reads in a row on {self.where} ({exc})"
                    ) from None
                stop.wait(period)


PLUGINS = [Mpu6050Device]
