"""The environmental board as a Modbus RTU slave on a pseudo-terminal (register map in ``registers``).

It answers 0x03 / 0x04 / 0x06 for its own slave address, with Modbus exceptions for unknown
functions (0x01), addresses (0x02) and values (0x03), ignores other addresses and frames with a
bad CRC (as a slave must), and drops a partial frame after a silence (the t3.5 rule). Readings
come from ``environment(t) -> EnvReading`` (default: clean air in a damp trench) plus noise, and
are refreshed every ``update_s``. Faults: the base class's byte/frame faults on responses and its
``faults`` schedule (a ``freeze`` answers every request with the last response sent before it, old
sequence number included), ``status_bits`` (sensor faults, warm-up) and ``warmup_s``.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from trenchbot.core.faults import FAULTS_DESCRIPTION, Faults, FaultSpec
from trenchbot.plugins.sensors.envboard import modbus_rtu as m
from trenchbot.plugins.sensors.envboard import registers as reg
from trenchbot.plugins.sensors.pty_fake import DriverWithOwnFake, PtyFake

Environment = Callable[[float], reg.EnvReading]


def clean_air(t: float) -> reg.EnvReading:
    return reg.EnvReading(0.0, 2.0, 0.0, 20.9, 18.5, 82.0, 0.0, 0, 0)


class FakeEnvBoard(PtyFake):
    what = "fake environmental board"

    def __init__(
        self,
        *,
        link: str | Path | None = None,
        seed: int = 0,
        slave: int = 1,
        environment: Environment = clean_air,
        update_s: float = 0.2,
        warmup_s: float = 0.0,
        noise: float = 0.01,
        faults: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(link=link, seed=seed, tick_s=0.002, faults=faults, clock=clock)
        self.slave = slave
        self.environment = environment
        self.update_s = update_s
        self.warmup_s = warmup_s
        self.noise = noise
        self.status_bits = 0
        self.requests: list[m.Request] = []
        self.responses = 0

    def on_plug(self) -> None:
        self._decoder = m.RequestDecoder()
        self._t_boot = time.monotonic()
        self._last_byte = 0.0
        self._next_update = 0.0
        self.sequence = 0
        self.inputs = [0] * reg.INPUT_COUNT
        self.holding = {reg.HOLD_ADDRESS: self.slave, reg.HOLD_BAUD: 0, reg.HOLD_AVERAGING: 4,
                        reg.HOLD_DEVICE_ID: reg.DEVICE_ID, reg.HOLD_FIRMWARE: 0x0102}
        self._update(time.monotonic())

    def _update(self, now: float) -> None:
        t = now - self._t_boot
        truth = self.environment(t)
        jitter = 1.0 + self.noise * float(self.rng.normal())
        status = truth.status | self.status_bits | (reg.STATUS_WARMING_UP if t < self.warmup_s else 0)
        self.sequence = (self.sequence + 1) & 0xFFFF
        self.last_truth = truth
        self.inputs = reg.encode_inputs(truth._replace(
            ch4_lel=truth.ch4_lel * jitter, co_ppm=truth.co_ppm * jitter, h2s_ppm=truth.h2s_ppm * jitter,
            status=status, sequence=self.sequence,
        ))

    def on_tick(self, now: float) -> None:
        if now >= self._next_update:
            self._next_update = now + self.update_s
            self._update(now)
        if self._last_byte and now - self._last_byte > 0.05:
            self._decoder.clear()  # t3.5: a frame never continues after a silence
            self._last_byte = 0.0

    def on_bytes(self, data: bytes) -> None:
        self._last_byte = time.monotonic()
        for request in self._decoder.feed(data):
            self.requests.append(request)
            if request.slave != self.slave:
                continue  # another slave's, or broadcast (not used)
            self._answer(request)

    def _answer(self, q: m.Request) -> None:
        fn = q.function
        if fn in (m.READ_INPUT, m.READ_HOLDING):
            if not 1 <= q.value <= m.MAX_READ:
                self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_VALUE))
                return
            addresses = range(q.address, q.address + q.value)
            if fn == m.READ_INPUT:
                if q.address + q.value > reg.INPUT_COUNT:
                    self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_ADDRESS))
                    return
                values = [self.inputs[a] for a in addresses]
            else:
                if any(a not in self.holding for a in addresses):
                    self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_ADDRESS))
                    return
                values = [self.holding[a] for a in addresses]
            self._reply(m.encode_read_response(self.slave, fn, values))
        elif fn == m.WRITE_SINGLE:
            if q.address not in (reg.HOLD_ADDRESS, reg.HOLD_BAUD, reg.HOLD_AVERAGING):
                self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_ADDRESS))
                return
            ok = {reg.HOLD_ADDRESS: 1 <= q.value <= 247, reg.HOLD_BAUD: q.value in reg.BAUD_CODES,
                  reg.HOLD_AVERAGING: 1 <= q.value <= 64}[q.address]
            if not ok:
                self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_VALUE))
                return
            self.holding[q.address] = q.value
            self._reply(m.with_crc(struct.pack(">BBHH", self.slave, fn, q.address, q.value)))  # echo
        else:
            self._reply(m.encode_exception(self.slave, fn, m.EXC_ILLEGAL_FUNCTION))

    def _reply(self, frame: bytes) -> None:
        self.responses += 1
        self.emit_frame(frame, checksum_at=-1)


def _plugin() -> type:
    from pydantic import Field
    from trenchbot.plugins.sensors.envboard.driver import EnvModbusDevice

    class EnvFakePty(DriverWithOwnFake, EnvModbusDevice):
        """The env-modbus driver against a fake environmental board (Modbus RTU slave) on its own pty."""

        name = "env-fake-pty"

        class Config(EnvModbusDevice.Config):
            port: str = Field("", description="ignored: set to the fake's pty at configure")
            faults: Faults = Field(default_factory=list, description=FAULTS_DESCRIPTION)

        config: Config

        def start_fake(self) -> FakeEnvBoard:
            seed = int(self.context.rng(self.instance_id).integers(0, 2**31))
            return FakeEnvBoard(seed=seed, slave=self.config.slave, faults=self.config.faults).start()

    return EnvFakePty


EnvFakePty = _plugin()
PLUGINS = [EnvFakePty]
