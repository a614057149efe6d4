"""MPU6050 driver on the register-level fake bus: set-up registers, scaling, FIFO, calibration, clones."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, DeviceError, DeviceNotFound
from trenchbot.plugins.sensors.mpu6050 import registers as r
from trenchbot.plugins.sensors.mpu6050.driver import Mpu6050, Mpu6050Device
from trenchbot.plugins.sensors.mpu6050.fake import FakeMpu6050Bus, FakeMpu6050Device

from .helpers import drain


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_setup_writes_the_200_hz_configuration() -> None:
    bus = FakeMpu6050Bus()
    assert bus.asleep  # powers up asleep
    Mpu6050(bus).setup(fifo=True)
    regs = bus.regs
    assert (regs[r.PWR_MGMT_1], regs[r.CONFIG], regs[r.SMPLRT_DIV], regs[r.GYRO_CONFIG], regs[r.ACCEL_CONFIG]) == (
        0x01, 0x03, 4, 0x08, 0x08)
    assert (regs[r.FIFO_EN], regs[r.USER_CTRL]) == (0x78, 0x40) and bus.sample_rate() == 200.0
    assert bus.writes[0] == (r.PWR_MGMT_1, r.PWR_DEVICE_RESET)


@pytest.mark.parametrize(("rate", "dlpf", "div"), [(200.0, 3, 4), (1000.0, 1, 0), (100.0, 5, 9), (1000.0, 0, 7)])
def test_sample_rate_divider(rate: float, dlpf: int, div: int) -> None:
    assert r.sample_rate_divider(rate, dlpf) == div


def test_impossible_rates_and_ranges_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="300 Hz"):
        r.sample_rate_divider(300.0, 3)
    with pytest.raises(ConfigError, match="gyro range"):
        r.gyro_config_byte(300)


def test_burst_reads_scale_to_si_units() -> None:
    clock = ManualClock()
    motion = lambda t: ((0.5, -0.25, 1.0), (90.0, 0.0, -45.0))  # noqa: E731
    bus = FakeMpu6050Bus(motion=motion, accel_noise_g=0, gyro_noise_dps=0, clock=clock)
    chip = Mpu6050(bus)
    chip.setup(fifo=False)
    clock.t = 0.01
    a, g, temp = chip.scale(chip.read_burst())
    assert a == pytest.approx((0.5 * r.GRAVITY, -0.25 * r.GRAVITY, r.GRAVITY), abs=2e-3)
    assert g == pytest.approx((math.radians(90.0), 0.0, math.radians(-45.0)), abs=1e-3)
    assert temp == pytest.approx(25.0, abs=0.01)


def test_fifo_reads_whole_samples_in_chunks_and_resets_on_overflow() -> None:
    clock = ManualClock()
    bus = FakeMpu6050Bus(clock=clock)
    chip = Mpu6050(bus)
    chip.setup(fifo=True)
    clock.t = 0.1  # 20 samples at 200 Hz
    samples = chip.read_fifo()
    assert len(samples) == 20 and all(s.temp is None for s in samples)
    assert all(abs(s.az * chip.accel_scale - r.GRAVITY) < 0.2 for s in samples)
    clock.t = 1.0  # 180 samples = 2160 bytes > 1024: overflow, the stream is out of alignment
    assert chip.read_fifo() == [] and chip.fifo_resets == 1
    clock.t = 1.05
    assert len(chip.read_fifo()) == 10  # aligned again after the reset


def test_smbus_block_limit_is_respected() -> None:
    bus = FakeMpu6050Bus()
    with pytest.raises(ValueError):
        bus.read_i2c_block_data(0x68, r.FIFO_R_W, 33)


def test_gyro_bias_is_calibrated_at_rest_and_motion_is_refused() -> None:
    bus = FakeMpu6050Bus(gyro_noise_dps=0.05)
    chip = Mpu6050(bus)
    chip.setup(fifo=False)
    bias = chip.calibrate(40)
    assert np.degrees(bias) == pytest.approx((0.6, -0.4, 0.9), abs=0.05)
    shaking = FakeMpu6050Bus(motion=lambda t: ((0, 0, 1), (30 * math.sin(200 * t), 0, 0)))
    chip = Mpu6050(shaking)
    chip.setup(fifo=False)
    with pytest.raises(DeviceError, match="at rest"):
        chip.calibrate(40)


def test_clone_who_am_i_warns_but_works(caplog: pytest.LogCaptureFixture, wall_context: RuntimeContext) -> None:
    dev = FakeMpu6050Device({"reported_who_am_i": 0x70, "read_mode": "burst"}, context=wall_context)
    try:
        with caplog.at_level(logging.WARNING, logger="trenchbot.sensors.mpu6050"):
            dev.setup()
        assert dev.who_am_i_warning and "0x70 (a known clone value)" in caplog.text
        samples = drain(dev, lambda got: len(got) >= 10)
        assert samples[-1].angular_velocity == pytest.approx((0, 0, 0), abs=0.01)  # bias removed
        assert samples[-1].linear_acceleration[2] == pytest.approx(r.GRAVITY, abs=0.1)
    finally:
        dev.close()
    allowed = FakeMpu6050Device({"reported_who_am_i": 0x70, "who_am_i": [0x68, 0x70]}, context=RuntimeContext())
    allowed.configure()
    assert not allowed.who_am_i_warning
    allowed.close()


def test_fifo_device_delivers_about_200_samples_per_second(wall_context: RuntimeContext) -> None:
    dev = FakeMpu6050Device({"calibration_samples": 0}, context=wall_context)
    try:
        dev.setup()
        t0 = wall_context.clock.now()
        samples = drain(dev, lambda got: len(got) >= 60)
        steps = np.diff([m.header.stamp for m in samples])
        assert np.median(steps) == pytest.approx(1 / 200, rel=0.05)  # stamped at the sample period
        assert np.all(steps > 0)
    finally:
        dev.close()
    assert t0 >= 0


def test_missing_bus_and_silent_address_are_named() -> None:
    dev = Mpu6050Device({"bus": "/dev/i2c-trenchbot-none", "calibration_samples": 0}, context=RuntimeContext())
    with pytest.raises(DeviceNotFound, match="/dev/i2c-trenchbot-none"):
        dev.configure()
    dev.close()
    class ChipAt68(FakeMpu6050Device):
        def open_bus(self) -> FakeMpu6050Bus:
            return FakeMpu6050Bus(0x68)

    wrong = ChipAt68({"address": 0x69}, context=RuntimeContext())
    with pytest.raises(DeviceNotFound, match="no MPU6050 answers at address 0x69"):
        wrong.configure()
    wrong.close()
