"""One contract suite over every driver/fake pair, and over real hardware when an env variable names it.

Fakes run in CI. Hardware runs where the variables are set (skipped otherwise):

- ``TRENCHBOT_RPLIDAR_PORT`` (e.g. /dev/ttyUSB0; ``TRENCHBOT_RPLIDAR_BAUD`` optional)
- ``TRENCHBOT_MPU6050_BUS`` (e.g. 1; ``TRENCHBOT_MPU6050_ADDRESS`` optional, 0x68)
- ``TRENCHBOT_CHASSIS_PORT`` (only zero speeds are ever commanded)
- ``TRENCHBOT_ENV_PORT`` (``TRENCHBOT_ENV_BAUD``, ``TRENCHBOT_ENV_SLAVE`` optional)
- ``TRENCHBOT_ASTRA_REDIST`` (the OpenNI2 Redist folder)
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.clock import WallClock
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceError, DeviceNotFound, DeviceTimeout
from trenchbot.core.kinds import Actuator, Device
from trenchbot.core.messages import (
    DepthImage,
    GasReading,
    HumidityReading,
    Image,
    ImuSample,
    LaserScan,
    TemperatureReading,
    TrackCommand,
    WaterLevelReading,
    WheelOdometry,
    stamp_of,
)
from trenchbot.core.plugin import LifecycleState
from trenchbot.plugins.sensors.astra import AstraDepth, UvcCamera
from trenchbot.plugins.sensors.chassis.driver import SerialChassis
from trenchbot.plugins.sensors.chassis.fake import FakeChassis
from trenchbot.plugins.sensors.mpu6050.driver import Mpu6050Device
from trenchbot.plugins.sensors.mpu6050.fake import FakeMpu6050Device
from trenchbot.plugins.sensors.rplidar.driver import RplidarDevice
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar

from .helpers import drain

ABSENT = "/dev/trenchbot-no-such-port"


@dataclass
class Pair:
    """How to build one device against its fake (or the real thing)."""

    name: str
    build: Callable[[list[Any], RuntimeContext], tuple[Device, Any]]
    types: tuple[type, ...]
    min_messages: int = 3
    absent: Callable[[RuntimeContext], Device] | None = None
    absent_names: str = ABSENT
    hardware_env: str | None = None
    serial_fake: bool = False
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def is_hardware(self) -> bool:
        return self.hardware_env is not None


def _rplidar(mode: str) -> Callable[[list[Any], RuntimeContext], tuple[Device, Any]]:
    def build(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
        fake = FakeRplidar(speedup=5).start()
        fakes.append(fake)
        params = {"port": fake.port, "mode": mode, "motor_spinup_s": 0.0, "reset_settle_s": 0.05,
                  "reconnect_timeout_s": 0.3, "response_timeout_s": 0.5, "min_points": 10}
        return RplidarDevice(params, context=ctx, instance_id="lidar"), fake

    return build


def _chassis(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
    fake = FakeChassis().start()
    fakes.append(fake)
    return SerialChassis({"port": fake.port, "response_timeout_s": 0.5, "status_timeout_s": 0.5},
                         context=ctx, instance_id="chassis"), fake


def _env(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
    pytest.importorskip("minimalmodbus")
    from trenchbot.plugins.sensors.envboard.driver import EnvModbusDevice
    from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard

    fake = FakeEnvBoard().start()
    fakes.append(fake)
    return EnvModbusDevice({"port": fake.port, "poll_hz": 10, "timeout_s": 0.2, "max_failures": 3},
                           context=ctx, instance_id="env"), fake


def _mpu(mode: str) -> Callable[[list[Any], RuntimeContext], tuple[Device, Any]]:
    def build(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
        device = FakeMpu6050Device({"read_mode": mode, "calibration_samples": 10, "max_bus_errors": 3},
                                   context=ctx, instance_id="imu")
        return device, device  # the fake bus is made at configure; unplug goes through the device

    return build


def _astra(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
    device = AstraDepth({"backend": "fake", "fps": 30, "frame_timeout_s": 0.5}, context=ctx, instance_id="depth")
    return device, device


def _uvc(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
    device = UvcCamera({"backend": "fake", "width": 64, "height": 48, "fps": 30}, context=ctx, instance_id="cam")
    return device, None


def _hardware(env: str, cls: type[Device], params: Callable[[str], dict[str, Any]]) -> Callable[..., tuple[Device, Any]]:
    def build(fakes: list[Any], ctx: RuntimeContext) -> tuple[Device, Any]:
        return cls(params(os.environ[env]), context=ctx, instance_id="hw"), None

    return build


def _env_hw_params(port: str) -> dict[str, Any]:
    return {"port": port, "baudrate": int(os.environ.get("TRENCHBOT_ENV_BAUD", "9600")),
            "slave": int(os.environ.get("TRENCHBOT_ENV_SLAVE", "1"))}


def _env_hw_cls() -> type[Device]:
    from trenchbot.plugins.sensors.envboard.driver import EnvModbusDevice

    return EnvModbusDevice


ENV_TYPES = (GasReading, TemperatureReading, HumidityReading, WaterLevelReading)

PAIRS = [
    Pair("rplidar-standard", _rplidar("standard"), (LaserScan,), serial_fake=True,
         absent=lambda ctx: RplidarDevice({"port": ABSENT}, context=ctx)),
    Pair("rplidar-express", _rplidar("express"), (LaserScan,), serial_fake=True),
    Pair("chassis-serial", _chassis, (WheelOdometry,), serial_fake=True,
         absent=lambda ctx: SerialChassis({"port": ABSENT}, context=ctx)),
    Pair("env-modbus", _env, ENV_TYPES, min_messages=14, serial_fake=True,
         absent=lambda ctx: _env_hw_cls()({"port": ABSENT}, context=ctx)),
    Pair("mpu6050-fifo", _mpu("fifo"), (ImuSample,), min_messages=20,
         absent=lambda ctx: Mpu6050Device({"bus": ABSENT, "calibration_samples": 0}, context=ctx)),
    Pair("mpu6050-burst", _mpu("burst"), (ImuSample,), min_messages=20),
    Pair("astra-depth", _astra, (DepthImage,)),
    Pair("uvc-camera", _uvc, (Image,)),
    Pair("hw-rplidar", _hardware("TRENCHBOT_RPLIDAR_PORT", RplidarDevice, lambda port: {
        "port": port, "baudrate": int(os.environ.get("TRENCHBOT_RPLIDAR_BAUD", "115200"))}),
        (LaserScan,), hardware_env="TRENCHBOT_RPLIDAR_PORT"),
    Pair("hw-mpu6050", _hardware("TRENCHBOT_MPU6050_BUS", Mpu6050Device, lambda bus: {
        "bus": int(bus) if bus.isdigit() else bus,
        "address": int(os.environ.get("TRENCHBOT_MPU6050_ADDRESS", "0x68"), 0)}),
        (ImuSample,), min_messages=20, hardware_env="TRENCHBOT_MPU6050_BUS"),
    Pair("hw-chassis", _hardware("TRENCHBOT_CHASSIS_PORT", SerialChassis, lambda port: {"port": port}),
         (WheelOdometry,), hardware_env="TRENCHBOT_CHASSIS_PORT"),
    Pair("hw-env", lambda fakes, ctx: (_env_hw_cls()(_env_hw_params(os.environ["TRENCHBOT_ENV_PORT"]), context=ctx), None),
         ENV_TYPES, min_messages=7, hardware_env="TRENCHBOT_ENV_PORT"),
    Pair("hw-astra", _hardware("TRENCHBOT_ASTRA_REDIST", AstraDepth, lambda redist: {"redist": redist}),
         (DepthImage,), hardware_env="TRENCHBOT_ASTRA_REDIST"),
]


def pair_param(pair: Pair) -> Any:
    marks = []
    if pair.is_hardware:
        marks.append(pytest.mark.hardware)
        if not os.environ.get(pair.hardware_env or ""):
            marks.append(pytest.mark.skip(reason=f"set {pair.hardware_env} to run against real hardware"))
    return pytest.param(pair, id=pair.name, marks=marks)


ALL = [pair_param(p) for p in PAIRS]
FAKES = [pair_param(p) for p in PAIRS if not p.is_hardware]


def _unplug(pair: Pair, fake: Any) -> None:
    if isinstance(fake, FakeMpu6050Device):
        fake.fake_bus.unplugged = True
    elif isinstance(fake, AstraDepth):
        fake.backend.unplugged = True  # type: ignore[union-attr]
    else:
        fake.unplug()


@pytest.mark.parametrize("pair", ALL)
def test_brings_up_streams_in_order_and_shuts_down(pair: Pair, fakes: list[Any], wall_context: RuntimeContext) -> None:
    device, _ = pair.build(fakes, wall_context)
    try:
        device.configure()
        device.activate()
        messages = drain(device, lambda got: len(got) >= pair.min_messages, timeout=8.0)
        assert all(isinstance(m, pair.types) for m in messages), {type(m).__name__ for m in messages}
        stamps = [stamp_of(m) for m in messages]
        assert stamps == sorted(stamps)
        assert device.read(-1.0) == []  # nothing is stamped before the start
        cut = wall_context.clock.now()
        assert all(stamp_of(m) <= cut for m in device.read(cut))
        if isinstance(device, Actuator):
            device.send(TrackCommand(cut, 0.0, 0.0))
            device.stop()
        device.deactivate()
        assert device.state is LifecycleState.CONFIGURED
    finally:
        device.close()
    assert device.state is LifecycleState.CLOSED
    device.close()


@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].absent is not None])
def test_an_absent_device_fails_fast_naming_it(pair: Pair) -> None:
    assert pair.absent is not None
    device = pair.absent(RuntimeContext())
    t0 = time.monotonic()
    with pytest.raises(DeviceNotFound, match=ABSENT):
        device.configure()
    assert time.monotonic() - t0 < 2.0
    device.close()
    assert device.state is LifecycleState.CLOSED


@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].serial_fake])
def test_a_silent_device_times_out_at_configure_naming_the_port(pair: Pair, fakes: list[Any]) -> None:
    device, fake = pair.build(fakes, RuntimeContext())
    fake.faults.silent = True
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=fake.port):
        device.configure()
    assert time.monotonic() - t0 < 4.0
    device.close()


@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].name != "uvc-camera"])
def test_unplugging_ends_in_a_device_error(pair: Pair, fakes: list[Any], wall_context: RuntimeContext) -> None:
    device, fake = pair.build(fakes, wall_context)
    try:
        device.setup()
        drain(device, lambda got: len(got) >= 1, timeout=5.0)
        _unplug(pair, fake)
        deadline = time.monotonic() + 6.0
        with pytest.raises(DeviceError):
            while time.monotonic() < deadline:
                device.read(float("inf"))
                time.sleep(0.02)
    finally:
        device.close()
    assert device.state is LifecycleState.CLOSED


@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].serial_fake])
def test_streams_through_garbage_bad_checksums_and_truncated_frames(
    pair: Pair, fakes: list[Any], wall_context: RuntimeContext
) -> None:
    device, fake = pair.build(fakes, wall_context)
    try:
        device.configure()
        f = fake.faults
        f.garbage_rate, f.bad_checksum_rate, f.truncate_rate, f.corrupt_rate = 0.05, 0.05, 0.03, 0.0005
        device.activate()
        messages = drain(device, lambda got: len(got) >= pair.min_messages, timeout=8.0)
        assert all(isinstance(m, pair.types) for m in messages)
    finally:
        device.close()


@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].name == "chassis-serial"])
def test_actuator_stop_works_from_every_state(pair: Pair, fakes: list[Any]) -> None:
    device, fake = pair.build(fakes, RuntimeContext())
    assert isinstance(device, Actuator)
    device.stop()  # created
    device.configure()
    device.stop()  # configured
    device.activate()
    device.stop()  # active
    fake.unplug()
    device.stop()  # port gone
    device.close()
    device.stop()  # closed


fault_rates = st.tuples(
    st.sampled_from([0.0, 0.001, 0.01, 0.05]),  # corrupt_rate per byte
    st.sampled_from([0.0, 0.1, 0.5]),  # garbage_rate
    st.sampled_from([0.0, 0.1, 0.5]),  # bad_checksum_rate
    st.sampled_from([0.0, 0.1, 0.3]),  # truncate_rate
)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("pair", [p for p in FAKES if p.values[0].serial_fake])
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rates=fault_rates)
def test_random_faults_give_data_or_a_device_error_never_anything_else(
    pair: Pair, rates: tuple[float, float, float, float]
) -> None:
    started: list[Any] = []
    device, fake = pair.build(started, RuntimeContext(clock=WallClock()))
    f = fake.faults
    f.corrupt_rate, f.garbage_rate, f.bad_checksum_rate, f.truncate_rate = rates
    t0 = time.monotonic()
    try:
        device.setup()
        got: list[Any] = []
        while len(got) < 2 and time.monotonic() - t0 < 1.5:
            got += device.read(float("inf"))
            time.sleep(0.02)
        assert all(isinstance(m, pair.types) for m in got)
    except DeviceError:
        pass  # a typed error (timeout, protocol, disconnected) is an allowed outcome
    finally:
        device.close()
        for started_fake in started:
            started_fake.stop()
    assert time.monotonic() - t0 < 10.0
