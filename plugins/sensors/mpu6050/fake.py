"""A register-level fake of an MPU6050 on an I2C bus, with smbus2's call signatures.

128 registers with auto-increment block reads, power-up asleep (PWR_MGMT_1 = 0x40), a device reset
bit, the sample-rate divider and DLPF from CONFIG, full-scale ranges from GYRO/ACCEL_CONFIG, a
1024-byte FIFO fed with 12-byte accel+gyro samples at the sample rate while enabled (overflow
keeps the newest bytes and sets INT_STATUS bit 4, so the stream goes out of alignment as on the
chip), FIFO_R_W that pops bytes, INT_STATUS cleared on read, and smbus2's 32-byte block limit.

Time comes from ``clock`` (``time.monotonic`` by default; tests may pass their own). The motion
is a callable ``t -> (accel_g xyz, gyro_dps xyz)``; the default is a level robot at rest with a
constant gyro bias. Faults: ``nack_rate`` (OSError 121 per transaction, as a bus glitch),
``unplugged`` (every call fails with ENXIO), ``corrupt_rate`` (random bytes in block reads),
``who_am_i`` (e.g. a clone's 0x70), and the ``faults`` schedule (:mod:`trenchbot.core.faults`,
seconds since the bus was made, seeded from ``seed``): ``silence`` NACKs every transaction (OSError
121: no byte comes back), ``disconnect`` fails every one with ENXIO (the chip keeps power and its
registers, so reads work again after it), ``garbage`` replaces each byte read at the spec's
``rate``, and ``freeze`` makes the chip repeat its last sample in the data registers and the FIFO.
"""

from __future__ import annotations

import errno
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
from trenchbot.core.faults import FAULTS_DESCRIPTION, Faults, FaultSchedule, FaultSpec
from trenchbot.plugins.sensors.mpu6050 import registers as r

Motion = Callable[[float], tuple[tuple[float, float, float], tuple[float, float, float]]]

DEFAULT_GYRO_BIAS_DPS = (0.6, -0.4, 0.9)


def at_rest(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    return (0.0, 0.0, 1.0), DEFAULT_GYRO_BIAS_DPS


class FakeMpu6050Bus:
    """Fake ``smbus2.SMBus`` with one MPU6050 on it (see the module docstring)."""

    def __init__(
        self,
        address: int = r.ADDRESS_AD0_LOW,
        *,
        who_am_i: int = r.WHO_AM_I_GENUINE,
        motion: Motion = at_rest,
        accel_noise_g: float = 0.002,
        gyro_noise_dps: float = 0.05,
        temperature_c: float = 25.0,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
        faults: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
    ) -> None:
        self.address = address
        self.who_am_i = who_am_i
        self.motion = motion
        self.accel_noise_g = accel_noise_g
        self.gyro_noise_dps = gyro_noise_dps
        self.temperature = temperature_c
        self.rng = np.random.default_rng(seed)
        self.clock = clock
        self.nack_rate = 0.0
        self.corrupt_rate = 0.0
        self.unplugged = False
        self.transactions = 0
        self.writes: list[tuple[int, int]] = []
        self._lock = threading.Lock()
        self.schedule = FaultSchedule(faults, rng=np.random.default_rng((seed, 0xFA17)), where="faults")
        self._t0 = clock()
        self._last_sample: r.RawSample | None = None
        self.power_on()

    def fault_now(self) -> FaultSpec | None:
        """The scheduled fault active now (seconds since the bus was made), or None."""
        return self.schedule.active(self.clock() - self._t0) if self.schedule else None

    # ------------------------------------------------------------------ chip state

    def power_on(self) -> None:
        self.regs = bytearray(128)
        self.regs[r.PWR_MGMT_1] = r.PWR_SLEEP
        self.regs[r.WHO_AM_I] = self.who_am_i
        self.fifo = bytearray()
        self._t_last = self.clock()
        self._samples_made = 0.0

    @property
    def asleep(self) -> bool:
        return bool(self.regs[r.PWR_MGMT_1] & r.PWR_SLEEP) or (self.regs[r.PWR_MGMT_1] & 0x07) == 7

    def sample_rate(self) -> float:
        return r.gyro_output_rate(self.regs[r.CONFIG] & 0x07) / (1 + self.regs[r.SMPLRT_DIV])

    def _sample(self, t: float) -> r.RawSample:
        (ax, ay, az), (gx, gy, gz) = self.motion(t)
        a_lsb = r.ACCEL_LSB_PER_G[[2, 4, 8, 16][(self.regs[r.ACCEL_CONFIG] >> 3) & 3]]
        g_lsb = r.GYRO_LSB_PER_DPS[[250, 500, 1000, 2000][(self.regs[r.GYRO_CONFIG] >> 3) & 3]]
        an = self.rng.normal(0.0, self.accel_noise_g, 3)
        gn = self.rng.normal(0.0, self.gyro_noise_dps, 3)

        def q(value: float) -> int:
            return int(max(-32768, min(32767, round(value))))

        return r.RawSample(
            q((ax + an[0]) * a_lsb),
            q((ay + an[1]) * a_lsb),
            q((az + an[2]) * a_lsb),
            q((self.temperature - 36.53) * 340.0),
            q((gx + gn[0]) * g_lsb),
            q((gy + gn[1]) * g_lsb),
            q((gz + gn[2]) * g_lsb),
        )

    def _advance(self) -> None:
        """Produce the samples due since the last bus transaction."""
        now = self.clock()
        dt = now - self._t_last
        self._t_last = now
        if self.asleep or dt <= 0:
            return
        rate = self.sample_rate()
        due = self._samples_made + dt * rate
        count = math.floor(due) - math.floor(self._samples_made)
        self._samples_made = due
        if count <= 0:
            return
        fifo_on = bool(self.regs[r.USER_CTRL] & r.USER_FIFO_EN) and self.regs[r.FIFO_EN] == r.FIFO_EN_ACCEL_GYRO
        start = now - (count - 1) / rate
        sample = None
        skip = max(0, count - 90)  # 90 samples (1080 bytes) already overflow the FIFO
        frozen = self._last_sample is not None and (spec := self.fault_now()) is not None and spec.kind == "freeze"
        for k in range(skip, count):
            sample = self._last_sample if frozen else self._sample(start + k / rate)
            assert sample is not None
            self._last_sample = sample
            if fifo_on:
                self.fifo += r.encode_fifo_sample(sample)
        if fifo_on and skip:
            self.regs[r.INT_STATUS] |= r.INT_FIFO_OFLOW
        if sample is not None:
            self.regs[r.ACCEL_XOUT_H : r.ACCEL_XOUT_H + r.BURST_SIZE] = r.encode_burst(sample)
            self.regs[r.INT_STATUS] |= r.INT_DATA_RDY
        if len(self.fifo) > r.FIFO_SIZE:
            del self.fifo[: len(self.fifo) - r.FIFO_SIZE]
            self.regs[r.INT_STATUS] |= r.INT_FIFO_OFLOW
        count_bytes = len(self.fifo)
        self.regs[r.FIFO_COUNTH] = count_bytes >> 8
        self.regs[r.FIFO_COUNTH + 1] = count_bytes & 0xFF

    # ------------------------------------------------------------------ bus side

    def _transaction(self, address: int) -> None:
        self.transactions += 1
        if self.unplugged:
            raise OSError(errno.ENXIO, "No such device or address")
        if address != self.address:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        if self.nack_rate > 0 and self.rng.random() < self.nack_rate:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        spec = self.fault_now()
        if spec is not None and spec.kind == "disconnect":
            raise OSError(errno.ENXIO, "No such device or address")
        if spec is not None and spec.kind == "silence":
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        self._advance()

    def _garbage(self, values: list[int]) -> list[int]:
        """What a read returns during a ``garbage`` fault: each byte replaced at the spec's rate."""
        spec = self.fault_now()
        if spec is None or spec.kind != "garbage" or not values:
            return values
        return list(self.schedule.corrupt_bytes(bytes(values), spec.rate))

    def _read_reg(self, reg: int) -> int:
        reg &= 0x7F
        if reg == r.FIFO_R_W:
            if not self.fifo:
                return 0xFF  # reading an empty FIFO gives junk
            value = self.fifo.pop(0)
            n = len(self.fifo)
            self.regs[r.FIFO_COUNTH], self.regs[r.FIFO_COUNTH + 1] = n >> 8, n & 0xFF
            return value
        value = self.regs[reg]
        if reg == r.INT_STATUS:
            self.regs[r.INT_STATUS] = 0
        return value

    def _write_reg(self, reg: int, value: int) -> None:
        reg &= 0x7F
        value &= 0xFF
        self.writes.append((reg, value))
        if reg == r.WHO_AM_I or reg in range(r.ACCEL_XOUT_H, r.ACCEL_XOUT_H + r.BURST_SIZE):
            return  # read-only
        if reg == r.PWR_MGMT_1 and value & r.PWR_DEVICE_RESET:
            self.power_on()
            return
        if reg == r.USER_CTRL and value & r.USER_FIFO_RESET:
            self.fifo.clear()
            self.regs[r.FIFO_COUNTH] = self.regs[r.FIFO_COUNTH + 1] = 0
            value &= ~r.USER_FIFO_RESET  # self-clearing
        if reg == r.FIFO_R_W:
            return
        self.regs[reg] = value

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        with self._lock:
            self._transaction(i2c_addr)
            return self._garbage([self._read_reg(register)])[0]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> None:
        with self._lock:
            self._transaction(i2c_addr)
            self._write_reg(register, value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: bool | None = None) -> list[int]:
        if length > r.I2C_BLOCK_MAX:
            raise ValueError("Desired block length over 32 bytes")  # smbus2's own check
        with self._lock:
            self._transaction(i2c_addr)
            if register == r.FIFO_R_W:
                out = [self._read_reg(r.FIFO_R_W) for _ in range(length)]
            else:
                out = [self._read_reg(register + k) for k in range(length) if register + k < 128]
            if self.corrupt_rate > 0:
                for k in range(len(out)):
                    if self.rng.random() < self.corrupt_rate:
                        out[k] = int(self.rng.integers(0, 256))
            return self._garbage(out)

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: list[int], force: bool | None = None) -> None:
        with self._lock:
            self._transaction(i2c_addr)
            for k, value in enumerate(data):
                self._write_reg(register + k, value)

    def close(self) -> None:
        pass

    def __enter__(self) -> FakeMpu6050Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fake_device_class() -> type:
    from pydantic import Field
    from trenchbot.plugins.sensors.mpu6050.driver import Mpu6050Device

    class FakeMpu6050Device(Mpu6050Device):
        """MPU6050 driver on a register-level fake bus (a level robot at rest): the real driver, no hardware."""

        name = "mpu6050-fake"

        class Config(Mpu6050Device.Config):
            reported_who_am_i: int = Field(r.WHO_AM_I_GENUINE, description="what the fake chip answers")
            calibration_samples: int = Field(20, ge=0)
            faults: Faults = Field(default_factory=list, description=FAULTS_DESCRIPTION)

        config: Config

        def open_bus(self) -> FakeMpu6050Bus:
            seed = int(self.context.rng(self.instance_id).integers(0, 2**31))
            self.fake_bus = FakeMpu6050Bus(self.config.address, who_am_i=self.config.reported_who_am_i, seed=seed,
                                           faults=self.config.faults)
            return self.fake_bus

        @property
        def where(self) -> str:
            return "fake I2C bus"

    return FakeMpu6050Device


FakeMpu6050Device = _fake_device_class()
PLUGINS = [FakeMpu6050Device]
