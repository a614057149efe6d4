"""The chassis controller board, simulated on a pseudo-terminal, speaking protocol v1 byte for byte.

It tracks SET_SPEED targets with an acceleration limit, integrates both tracks into encoder
counts, streams STATUS frames at the SET_STREAM rate, answers GET_INFO, NACKs what it does not
understand, and runs the board's watchdog: when no SET_SPEED arrives within the watchdog time
the targets drop to zero and STATUS carries FLAG_WATCHDOG until the next SET_SPEED.
Faults (the rates of :class:`~trenchbot.plugins.sensors.pty_fake.Faults`, the ``faults`` schedule:
a ``freeze`` repeats the last STATUS frame, its old board time and counts included) and ``estop`` /
``motor_fault`` flags are injectable; every decoded host frame is kept in :attr:`FakeChassis.frames`.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from trenchbot.core.faults import FAULTS_DESCRIPTION, Faults, FaultSpec
from trenchbot.plugins.sensors.chassis import protocol as p
from trenchbot.plugins.sensors.pty_fake import DriverWithOwnFake, PtyFake


class FakeChassis(PtyFake):
    what = "fake chassis controller"

    def __init__(
        self,
        *,
        link: str | Path | None = None,
        seed: int = 0,
        ticks_per_m: int = 4000,
        track_width_m: float = 0.25,
        max_speed_mm_s: int = 600,
        accel_mm_s2: float = 2000.0,
        watchdog_ms: int = 500,
        status_hz: int = 50,
        faults: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(link=link, seed=seed, tick_s=0.002, faults=faults, clock=clock)
        self.ticks_per_m = ticks_per_m
        self.track_width_m = track_width_m
        self.max_speed = max_speed_mm_s
        self.accel = accel_mm_s2
        self.power_on_watchdog_ms = watchdog_ms
        self.power_on_status_hz = status_hz
        self.frames: list[p.Frame] = []
        self.estop = False
        self.motor_fault = False
        self.watchdog_trips = 0

    def on_plug(self) -> None:
        self._decoder = p.FrameDecoder()
        self.target = [0.0, 0.0]
        self.speed = [0.0, 0.0]
        self.ticks = [0.0, 0.0]
        self.watchdog_ms = self.power_on_watchdog_ms
        self.status_hz = self.power_on_status_hz
        self._t_boot = -1.0
        self._t_last = -1.0
        self._last_cmd = -1.0
        self._next_status = 0.0
        self._watchdog_active = False
        self._encoders_reset = False

    # ------------------------------------------------------------------ host frames

    def on_bytes(self, data: bytes) -> None:
        for frame in self._decoder.feed(data):
            self.frames.append(frame)
            self._handle(frame)

    def _handle(self, frame: p.Frame) -> None:
        size = p.PAYLOAD_SIZES.get(frame.kind)
        if size is None or frame.kind >= 0x80:
            self.emit(p.nack(frame.kind, p.NACK_UNKNOWN_TYPE))
            return
        if len(frame.payload) != size:
            self.emit(p.nack(frame.kind, p.NACK_BAD_LENGTH))
            return
        if frame.kind == p.SET_SPEED:
            left, right = struct.unpack("<hh", frame.payload)
            limit = self.max_speed
            self.target = [float(max(-limit, min(limit, left))), float(max(-limit, min(limit, right)))]
            self._last_cmd = self._now
            self._watchdog_active = False
        elif frame.kind == p.STOP:
            self.target = [0.0, 0.0]
            self.speed = [0.0, 0.0]
        elif frame.kind == p.GET_INFO:
            self.emit_frame(
                p.Info(p.PROTOCOL_VERSION, 1, 4, self.ticks_per_m, round(self.track_width_m * 1000), self.watchdog_ms,
                       self.max_speed).encode(),
                checksum_at=-1,
            )
        elif frame.kind == p.SET_WATCHDOG:
            (ms,) = struct.unpack("<H", frame.payload)
            if not 50 <= ms <= 5000:
                self.emit(p.nack(frame.kind, p.NACK_OUT_OF_RANGE))
            else:
                self.watchdog_ms = ms
        elif frame.kind == p.RESET_ENCODERS:
            self.ticks = [0.0, 0.0]
            self._encoders_reset = True
        elif frame.kind == p.SET_STREAM:
            if frame.payload[0] > 200:
                self.emit(p.nack(frame.kind, p.NACK_OUT_OF_RANGE))
            else:
                self.status_hz = frame.payload[0]

    # ------------------------------------------------------------------ physics and streaming

    _now = 0.0

    def on_tick(self, now: float) -> None:
        if self._t_boot < 0:
            self._t_boot = self._t_last = now
            self._last_cmd = now
        self._now = now
        dt = now - self._t_last
        self._t_last = now
        if self._last_cmd >= 0 and (now - self._last_cmd) * 1000.0 > self.watchdog_ms:
            if (any(self.target) or any(self.speed)) and not self._watchdog_active:
                self.watchdog_trips += 1
            self.target = [0.0, 0.0]
            self._watchdog_active = True
        if self.estop or self.motor_fault:
            self.target = [0.0, 0.0]
        step = self.accel * dt
        for k in range(2):
            err = self.target[k] - self.speed[k]
            self.speed[k] += max(-step, min(step, err))
            self.ticks[k] += self.speed[k] / 1000.0 * self.ticks_per_m * dt
        if self.status_hz and now >= self._next_status:
            self._next_status = max(self._next_status + 1.0 / self.status_hz, now)
            self.emit_frame(self.status(now).encode(), checksum_at=-1)

    def status(self, now: float) -> p.Status:
        flags = (p.FLAG_WATCHDOG if self._watchdog_active else 0) | (p.FLAG_ESTOP if self.estop else 0)
        flags |= (p.FLAG_MOTOR_FAULT if self.motor_fault else 0) | (p.FLAG_ENCODERS_RESET if self._encoders_reset else 0)
        self._encoders_reset = False

        def i32(value: float) -> int:
            return ((int(value) + (1 << 31)) % (1 << 32)) - (1 << 31)

        return p.Status(
            round((now - self._t_boot) * 1000.0) & 0xFFFFFFFF,
            i32(self.ticks[0]),
            i32(self.ticks[1]),
            round(self.speed[0]),
            round(self.speed[1]),
            flags,
            24150,
        )

    @property
    def moving(self) -> bool:
        return any(abs(v) > 1e-6 for v in self.speed)


def _plugin() -> type:
    from pydantic import Field
    from trenchbot.plugins.sensors.chassis.driver import SerialChassis

    class ChassisFakePty(DriverWithOwnFake, SerialChassis):
        """The chassis-serial driver against a fake controller board on its own pty (protocol v1, no hardware)."""

        name = "chassis-fake-pty"

        class Config(SerialChassis.Config):
            port: str = Field("", description="ignored: set to the fake's pty at configure")
            board_ticks_per_m: int = Field(4000, gt=0, description="the fake board's encoder resolution")
            faults: Faults = Field(default_factory=list, description=FAULTS_DESCRIPTION)

        config: Config

        def start_fake(self) -> FakeChassis:
            seed = int(self.context.rng(f"{self.instance_id}:fake").integers(0, 2**31))
            return FakeChassis(ticks_per_m=self.config.board_ticks_per_m, seed=seed, faults=self.config.faults,
                               track_width_m=self.context.robot.track_width).start()

    return ChassisFakePty


ChassisFakePty = _plugin()
PLUGINS = [ChassisFakePty]
