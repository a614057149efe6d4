"""Environmental board: register map, Modbus RTU slave fake, the env-modbus driver (minimalmodbus)."""

from __future__ import annotations

from typing import Any

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import DeviceTimeout, ProtocolError
from trenchbot.core.messages import (
    GasReading,
    GasSpecies,
    HumidityReading,
    TemperatureReading,
    WaterLevelReading,
)
from trenchbot.plugins.sensors.envboard import modbus_rtu as mb
from trenchbot.plugins.sensors.envboard import registers as reg
from trenchbot.plugins.sensors.envboard.driver import reading_messages
from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard

from .helpers import drain

minimalmodbus = pytest.importorskip("minimalmodbus")

from trenchbot.plugins.sensors.envboard.driver import EnvBoardClient, EnvModbusDevice  # noqa: E402

TRENCH = reg.EnvReading(12.5, 35.0, 10.2, 19.45, -3.25, 91.5, 64.0, 0, 0)


def test_crc_matches_minimalmodbus_and_the_spec_example() -> None:
    request = mb.encode_read(1, mb.READ_INPUT, 0, 9)
    assert request[-2:] == bytes(minimalmodbus._calculate_crc(request[:-2]))
    assert mb.encode_read(1, mb.READ_HOLDING, 0, 1).hex(" ") == "01 03 00 00 00 01 84 0a"  # textbook frame


def test_register_map_round_trips_with_scaling_and_sign() -> None:
    values = reg.encode_inputs(TRENCH)
    assert values[reg.REG_TEMP] == (-325) & 0xFFFF and values[reg.REG_O2] == 1945
    assert reg.decode_inputs(values) == TRENCH
    with pytest.raises(ProtocolError, match="impossible"):
        reg.decode_inputs([0, 0, 0, 20000, 0, 0, 0, 0, 0])
    with pytest.raises(ProtocolError, match="9"):
        reg.decode_inputs([0] * 8)


def test_messages_leave_out_faulty_channels_and_gases_while_warming_up() -> None:
    msgs = reading_messages(TRENCH, 1.0)
    gases = {m.species: (m.value, m.unit) for m in msgs if isinstance(m, GasReading)}
    assert gases == {GasSpecies.CH4: (12.5, "%LEL"), GasSpecies.CO: (35.0, "ppm"), GasSpecies.H2S: (10.2, "ppm"),
                     GasSpecies.O2: (19.45, "%vol")}
    water = [m for m in msgs if isinstance(m, WaterLevelReading)]
    assert water[0].depth_m == pytest.approx(0.064)
    faulty = TRENCH._replace(status=(1 << reg.CHANNELS.index("H2S")) | (1 << reg.CHANNELS.index("humidity")))
    kinds = [(type(m).__name__, getattr(m, "species", None)) for m in reading_messages(faulty, 1.0)]
    assert ("GasReading", GasSpecies.H2S) not in kinds and ("HumidityReading", None) not in kinds
    warming = reading_messages(TRENCH._replace(status=reg.STATUS_WARMING_UP), 1.0)
    assert not any(isinstance(m, GasReading) for m in warming)
    assert any(isinstance(m, TemperatureReading) for m in warming)


def start(fakes: list[Any], **kwargs: Any) -> FakeEnvBoard:
    fake = FakeEnvBoard(**kwargs).start()
    fakes.append(fake)
    return fake


def test_driver_publishes_what_the_board_measures(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes, environment=lambda t: TRENCH, noise=0.0)
    dev = EnvModbusDevice({"port": fake.port, "poll_hz": 20}, context=wall_context)
    try:
        dev.setup()
        assert dev.identity["device_id"] == reg.DEVICE_ID and dev.identity["firmware_major"] == 1
        msgs = drain(dev, lambda got: len(got) >= 14)
    finally:
        dev.close()
    first = msgs[:7]
    assert len({m.header.stamp for m in first}) == 1
    assert [type(m) for m in first] == [GasReading] * 4 + [TemperatureReading, HumidityReading, WaterLevelReading]
    assert first[4].celsius == -3.25 and first[5].relative_percent == 91.5
    assert isinstance(first[5], HumidityReading)


def test_slave_exceptions_and_wrong_addresses_are_typed_errors(fakes: list[Any]) -> None:
    fake = start(fakes)
    client = EnvBoardClient(fake.port, 1, timeout=0.2)
    try:
        with pytest.raises(ProtocolError, match="refused"):
            client._call("read", client.instrument.read_registers, 0x50, 2, functioncode=4)  # illegal address
    finally:
        client.close()
    dev = EnvModbusDevice({"port": fake.port, "slave": 7, "timeout_s": 0.1}, context=RuntimeContext())
    with pytest.raises(DeviceTimeout, match="no Modbus slave 7 answers"):
        dev.configure()
    dev.close()


def test_writes_are_range_checked_by_the_board(fakes: list[Any]) -> None:
    fake = start(fakes)
    client = EnvBoardClient(fake.port, 1, timeout=0.2)
    try:
        client._call("write", client.instrument.write_register, reg.HOLD_AVERAGING, 16, functioncode=6)
        assert fake.holding[reg.HOLD_AVERAGING] == 16
        with pytest.raises(ProtocolError):
            client._call("write", client.instrument.write_register, reg.HOLD_AVERAGING, 500, functioncode=6)
        with pytest.raises(ProtocolError):
            client._call("write", client.instrument.write_register, reg.HOLD_DEVICE_ID, 1, functioncode=6)
    finally:
        client.close()


def test_repeated_failures_end_the_device(fakes: list[Any], wall_context: RuntimeContext) -> None:
    fake = start(fakes)
    dev = EnvModbusDevice({"port": fake.port, "poll_hz": 20, "timeout_s": 0.05, "max_failures": 3},
                          context=wall_context)
    try:
        dev.setup()
        drain(dev, lambda got: len(got) >= 7)
        fake.faults.silent = True
        with pytest.raises(DeviceTimeout, match="3 failed polls in a row"):
            drain(dev, lambda got: False, timeout=3.0)
    finally:
        dev.close()
