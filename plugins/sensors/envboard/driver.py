"""The ``env-modbus`` device: the environmental board polled over Modbus RTU with minimalmodbus.

Every poll reads the nine input registers in one transaction (function 0x04) and publishes one
GasReading per gas (CH4 %LEL, CO ppm, H2S ppm, O2 %vol), a TemperatureReading, a HumidityReading
and a WaterLevelReading, all with the same stamp. Channels the board flags as faulty are left out,
gases while it is warming up too. minimalmodbus's exceptions become typed errors: no answer ->
DeviceTimeout, a malformed answer or a slave exception -> ProtocolError, a vanished port ->
DeviceDisconnected; ``max_failures`` failed polls in a row end the device.

A poll whose sequence register (+1 per new measurement set) equals the last published one brings no
new measurement (the driver polls faster than the board measures, or the board is frozen): it is
counted in ``repeated_readings`` and not published; no new sequence for ``stale_timeout_s`` ends
the device with :class:`~trenchbot.core.errors.DeviceTimeout`.

minimalmodbus is the ``modbus`` extra (``pip install trenchbot[modbus]``); without it the device
fails at configure with that instruction.
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any, ClassVar

from pydantic import Field
from trenchbot.core.errors import (
    DeviceDisconnected,
    DeviceError,
    DeviceNotFound,
    DeviceTimeout,
    ProtocolError,
)
from trenchbot.core.messages import (
    GAS_UNITS,
    GasReading,
    GasSpecies,
    Header,
    HumidityReading,
    Message,
    TemperatureReading,
    WaterLevelReading,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.envboard import registers as reg
from trenchbot.plugins.sensors.threaded import ThreadedDevice


def _minimalmodbus() -> Any:
    try:
        import minimalmodbus
    except ImportError:
        raise DeviceError(
            "the env-modbus device needs minimalmodbus: pip install 'trenchbot[modbus]' (or pip install minimalmodbus)"
        ) from None
    return minimalmodbus


class EnvBoardClient:
    """One Modbus slave (the env board) on one port; every failure is a typed DeviceError."""

    def __init__(self, port: str | Any, slave: int = 1, *, baudrate: int = 9600, timeout: float = 0.3) -> None:
        """``port`` is a path, or any pyserial-like object (minimalmodbus accepts those too)."""
        mm = _minimalmodbus()
        self.mm = mm
        self.port = port if isinstance(port, str) else str(getattr(port, "port", "serial object"))
        self.slave = slave
        import serial

        try:
            self.instrument = mm.Instrument(port, slave, mode=mm.MODE_RTU, close_port_after_each_call=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceNotFound(f"env board: cannot open serial port {port!r}: {str(exc).splitlines()[0]}") from None
        self.instrument.serial.baudrate = baudrate
        self.instrument.serial.timeout = timeout
        self.instrument.clear_buffers_before_each_transaction = True

    def _call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        mm = self.mm
        import serial

        try:
            return fn(*args, **kwargs)
        except mm.NoResponseError:
            raise DeviceTimeout(f"env board (slave {self.slave}) on {self.port!r} did not answer {what}") from None
        except mm.SlaveReportedException as exc:
            raise ProtocolError(f"env board (slave {self.slave}) on {self.port!r} refused {what}: {exc}") from None
        except (mm.ModbusException, ValueError, TypeError, IndexError, KeyError) as exc:
            # minimalmodbus raises ValueError/TypeError from some checks on malformed responses
            raise ProtocolError(f"env board on {self.port!r}: bad answer to {what}: {exc}") from None
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(f"env board: serial port {self.port!r} went away: {exc}") from None

    def read_inputs(self) -> reg.EnvReading:
        values = self._call("read input registers", self.instrument.read_registers, reg.INPUT_BASE,
                            reg.INPUT_COUNT, functioncode=4)
        return reg.decode_inputs(list(values))

    def read_identity(self) -> dict[str, int]:
        values = self._call("read holding registers", self.instrument.read_registers, reg.HOLD_BASE,
                            reg.HOLD_COUNT, functioncode=3)
        if len(values) != reg.HOLD_COUNT:
            raise ProtocolError(f"env board: {len(values)} holding registers, expected {reg.HOLD_COUNT}")
        return {"address": values[0], "baud": reg.BAUD_CODES.get(values[1], -1), "averaging": values[2],
                "device_id": values[3], "firmware_major": values[4] >> 8, "firmware_minor": values[4] & 0xFF}

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a vanished port must not stop shut-down
            self.instrument.serial.close()


def reading_messages(reading: reg.EnvReading, stamp: float, frame_id: str = "env") -> list[Message]:
    """The messages of one poll; faulty channels (and gases while warming up) left out."""
    header = Header(stamp, frame_id)
    out: list[Message] = []
    gases = ((GasSpecies.CH4, "CH4", reading.ch4_lel), (GasSpecies.CO, "CO", reading.co_ppm),
             (GasSpecies.H2S, "H2S", reading.h2s_ppm), (GasSpecies.O2, "O2", reading.o2_vol))
    if not reading.warming_up:
        for species, channel, value in gases:
            if not reading.faulty(channel):
                out.append(GasReading(header, species, value, GAS_UNITS[species]))
    if not reading.faulty("temperature"):
        out.append(TemperatureReading(header, reading.temperature_c))
    if not reading.faulty("humidity"):
        out.append(HumidityReading(header, reading.humidity_rh))
    if not reading.faulty("water"):
        out.append(WaterLevelReading(header, reading.water_mm / 1000.0))
    return out


class EnvModbusDevice(ThreadedDevice):
    """Environmental sensor board over Modbus RTU: CH4, CO, H2S, O2, temperature, humidity, water level."""

    name: ClassVar[str] = "env-modbus"

    class Config(PluginConfig):
        port: str = Field("/dev/ttyUSB1", description="RS-485 adapter")
        baudrate: int = Field(9600, description="9600, 19200, 38400 or 115200 (holding register 0x101)")
        slave: int = Field(1, ge=1, le=247, description="Modbus slave address")
        poll_hz: float = Field(1.0, gt=0, le=20)
        timeout_s: float = Field(0.3, gt=0, description="per-transaction answer timeout")
        max_failures: int = Field(5, ge=1, description="failed polls in a row before the device is lost")
        check_identity: bool = Field(True, description="read the device id (0x5445) at configure")
        stale_timeout_s: float = Field(10.0, gt=0, description="no new measurement set (sequence register) "
                                       "this long -> DeviceTimeout (a frozen board)")
        frame_id: str = "env"

    config: Config

    def on_configure(self) -> None:
        self._init_worker_state()
        c = self.config
        self.client: EnvBoardClient | None = None
        self.client = EnvBoardClient(c.port, c.slave, baudrate=c.baudrate, timeout=c.timeout_s)
        self.failures = 0
        self.polls = 0
        self.repeated_readings = 0  # polls that brought the last measurement set again (not published)
        if c.check_identity:
            try:
                identity = self.client.read_identity()
            except DeviceTimeout:
                raise DeviceTimeout(
                    f"env {self.instance_id!r}: no Modbus slave {c.slave} answers on {c.port!r} at {c.baudrate} baud"
                ) from None
            if identity["device_id"] != reg.DEVICE_ID:
                raise ProtocolError(
                    f"env {self.instance_id!r}: slave {c.slave} on {c.port!r} has device id "
                    f"0x{identity['device_id']:04X}, expected 0x{reg.DEVICE_ID:04X} (another Modbus device?)"
                )
            self.identity = identity

    def on_activate(self) -> None:
        self.start_worker()

    def on_close(self) -> None:
        self.stop_worker()
        if getattr(self, "client", None) is not None:
            assert self.client is not None
            self.client.close()
            self.client = None

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        period = 1.0 / c.poll_hz
        clock = self.context.clock
        next_t = time.monotonic()
        failures = 0
        last_sequence: int | None = None
        fresh_at = time.monotonic()
        while not stop.is_set():
            assert self.client is not None
            try:
                reading = self.client.read_inputs()
                self.polls += 1
                failures = 0
                if reading.sequence == last_sequence:
                    self.repeated_readings += 1
                else:
                    last_sequence, fresh_at = reading.sequence, time.monotonic()
                    for message in reading_messages(reading, clock.now(), c.frame_id):
                        self.publish(message)
            except (DeviceTimeout, ProtocolError) as exc:
                failures += 1
                self.failures += 1
                if failures >= c.max_failures:
                    raise type(exc)(f"env {self.instance_id!r}: {failures} failed polls in a row; last: {exc}") from None
            if last_sequence is not None and time.monotonic() - fresh_at > c.stale_timeout_s:
                raise DeviceTimeout(
                    f"env {self.instance_id!r} on {c.port!r}: no new measurement set for {c.stale_timeout_s:.1f} s "
                    f"(sequence register stuck at {last_sequence}: board frozen?)"
                )
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))


PLUGINS = [EnvModbusDevice]
