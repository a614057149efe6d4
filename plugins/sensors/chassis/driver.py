"""The ``chassis-serial`` actuator: track speed commands out, encoder odometry in (protocol v1).

Bring-up: open the port, STOP, GET_INFO (ticks per metre, track width, limits), SET_WATCHDOG,
SET_STREAM. A worker thread decodes STATUS frames into :class:`~trenchbot.core.messages.WheelOdometry`
and keeps the link alive: it repeats the last command every ``1 / keepalive_hz`` so the board's
watchdog stays fed while the runtime is commanding, and sends zero speeds once no ``send`` has
arrived for ``command_timeout_s`` (a host-side watchdog on top of the board's). ``stop()`` writes
STOP at once from any state and never raises.

A STATUS frame whose board time equals the last one's (a frozen controller repeating its last
frame) is counted in ``repeated_status`` and not published; once only such frames have come for
``status_timeout_s``, the device ends with :class:`~trenchbot.core.errors.DeviceTimeout`.

Both watchdogs are counted and reported under ``chassis`` in the run's summary, each stall logged
once: ``watchdog_stops`` when the host watchdog stopped a moving command (the controller went
quiet), ``board_watchdog_stops`` when the board's STATUS raised its watchdog flag while the host
was still commanding motion (SET_SPEED frames lost on the link, or a keep-alive slower than the
board's ``watchdog_ms``).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any, ClassVar

from pydantic import Field
from trenchbot.core.errors import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from trenchbot.core.kinds import Actuator
from trenchbot.core.messages import TrackCommand
from trenchbot.core.plugin import LifecycleState, PluginConfig
from trenchbot.plugins.sensors.chassis import protocol as p
from trenchbot.plugins.sensors.chassis.odometry import TrackOdometry
from trenchbot.plugins.sensors.serial_link import SerialLink
from trenchbot.plugins.sensors.threaded import ObservedTimer, ThreadedDevice

log = logging.getLogger("trenchbot.sensors.chassis")


class ChassisClient:
    """Protocol v1 over one serial link: writes are locked (runtime thread and worker both send)."""

    def __init__(self, link: SerialLink, *, timeout: float = 1.0) -> None:
        self.link = link
        self.timeout = timeout
        self.decoder = p.FrameDecoder()
        self._wlock = threading.Lock()

    def send(self, frame: bytes) -> None:
        with self._wlock:
            self.link.write(frame)

    def frames(self) -> list[p.Frame]:
        return self.decoder.feed(self.link.read())

    def request_info(self) -> p.Info:
        self.send(p.get_info())
        waited = ObservedTimer(max_step=0.1)  # time this thread could not run is not the board's fault
        while waited.tick() < self.timeout:
            for frame in self.frames():
                if frame.kind == p.INFO:
                    return p.decode_info(frame)
                if frame.kind == p.NACK:
                    raise ProtocolError(f"chassis on {self.link.port!r} refused GET_INFO: NACK {p.decode_nack(frame)}")
        raise DeviceTimeout(f"chassis controller on {self.link.port!r} did not answer GET_INFO within {self.timeout:.1f} s")


class SerialChassis(ThreadedDevice, Actuator):
    """Crawler chassis controller over serial (protocol v1): track speeds out, encoder odometry in."""

    name: ClassVar[str] = "chassis-serial"

    class Config(PluginConfig):
        port: str = Field("/dev/ttyACM0", description="the sub-processor's serial port")
        baudrate: int = 115200
        response_timeout_s: float = Field(1.0, gt=0)
        ticks_per_m: float | None = Field(None, gt=0, description="encoder ticks per metre of track (default: board's INFO)")
        track_width: float | None = Field(None, gt=0, description="m (default: robot.track_width)")
        watchdog_ms: int = Field(300, ge=50, le=5000, description="board stops the tracks after this silence")
        status_hz: int = Field(50, ge=1, le=200, description="STATUS (odometry) rate")
        keepalive_hz: float = Field(10.0, gt=0, description="re-send the last command this often")
        command_timeout_s: float = Field(0.5, gt=0, description="host-side: no send() this long -> zero speeds")
        status_timeout_s: float = Field(1.0, gt=0, description="no STATUS this long -> DeviceTimeout")
        max_speed: float | None = Field(None, gt=0, description="m/s clamp (default: robot.max_linear_speed)")
        frame_id: str = "odom"

    config: Config

    def on_configure(self) -> None:
        self._init_worker_state()
        c = self.config
        self.link: SerialLink | None = None
        self.client: ChassisClient | None = None
        self.commands_sent = 0
        self.stops_sent = 0
        self.last_status: p.Status | None = None
        self.repeated_status = 0  # STATUS frames whose board time did not move (not published)
        self.watchdog_stops = 0  # host watchdog: a moving command went stale
        self.board_watchdog_stops = 0  # the board's watchdog flag came up while the host was commanding motion
        self.watchdog_times: list[float] = []  # run clock of each stop, host or board
        self._command = TrackCommand(0.0, 0.0, 0.0)
        self._command_time = -1.0
        self._moving_since = 0.0
        self.link = SerialLink(c.port, c.baudrate, timeout=0.02, what=f"chassis {self.instance_id!r} (chassis-serial)")
        self.client = ChassisClient(self.link, timeout=c.response_timeout_s)
        self.client.send(p.stop())
        self.link.flush_input(0.01)
        try:
            self.info = self.client.request_info()
        except DeviceTimeout as exc:
            raise DeviceTimeout(f"chassis {self.instance_id!r}: {exc}") from None
        ticks = c.ticks_per_m or float(self.info.ticks_per_m)
        width = c.track_width or self.context.robot.track_width
        self.odometry = TrackOdometry(ticks, width)
        self.max_speed = c.max_speed or self.context.robot.max_linear_speed
        self.client.send(p.set_watchdog(c.watchdog_ms))
        self.client.send(p.set_stream(c.status_hz))

    def on_activate(self) -> None:
        self.odometry.reset_counts()
        self.start_worker()

    def on_deactivate(self) -> None:
        self.stop()
        self.stop_worker()
        self.stop()

    def on_close(self) -> None:
        self.stop_worker()
        link = getattr(self, "link", None)
        if link is not None:
            with contextlib.suppress(DeviceError):
                if self.client is not None:
                    self.client.send(p.stop())
                    self.client.send(p.set_stream(0))
            link.close()
            self.link = None

    # ------------------------------------------------------------------ actuator

    def _speed_frame(self, command: TrackCommand) -> bytes:
        limit = self.max_speed
        left = max(-limit, min(limit, command.left))
        right = max(-limit, min(limit, command.right))
        return p.set_speed(round(left * 1000.0), round(right * 1000.0))

    def send(self, command: TrackCommand) -> None:
        if self.state is not LifecycleState.ACTIVE or self.client is None:
            raise DeviceError(f"chassis {self.instance_id!r}: send() while {self.state.value}, not active")
        now = time.monotonic()
        if not self._moving_command(now):
            self._moving_since = now  # start of this stretch of motion commands
        self._command = command
        self._command_time = now
        self.client.send(self._speed_frame(command))
        self.commands_sent += 1

    def _moving_command(self, now: float) -> bool:
        """The host is commanding motion: a non-zero command younger than ``command_timeout_s``."""
        c = self._command
        fresh = self._command_time >= 0 and now - self._command_time <= self.config.command_timeout_s
        return fresh and (c.left != 0.0 or c.right != 0.0)

    def _board_should_be_fed(self, now: float) -> bool:
        """Motion has been commanded long enough that a working link keeps the board's watchdog fed.

        (A flagged STATUS in the first ``watchdog_ms`` after the host starts commanding is the board's
        flag from before, not a new stop.)"""
        settle = self.config.watchdog_ms / 1000.0 + 2.0 / self.config.status_hz
        return self._moving_command(now) and now - self._moving_since > settle

    def report(self) -> dict[str, Any]:
        """summary.json ``chassis``: commands, stops, both watchdogs' settings and the stops they made."""
        c = self.config
        return {
            "chassis": {
                "commands": self.commands_sent,
                "stops": self.stops_sent,
                "watchdog_s": c.command_timeout_s,
                "board_watchdog_ms": c.watchdog_ms,
                "watchdog_stops": self.watchdog_stops,
                "board_watchdog_stops": self.board_watchdog_stops,
                "watchdog_stop_times_s": self.watchdog_times[:20],
            }
        }

    def stop(self) -> None:
        """STOP now; from any state, never raises (the port may already be gone)."""
        self._command = TrackCommand(0.0, 0.0, 0.0)
        self._command_time = -1.0
        client = getattr(self, "client", None)
        if client is None:
            return
        with contextlib.suppress(DeviceError):
            client.send(p.stop())
            self.stops_sent += 1

    # ------------------------------------------------------------------ worker

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        assert self.client is not None
        clock = self.context.clock
        last_status = ObservedTimer(max_step=0.1)  # since the last fresh STATUS (reads wait 0.02 s)
        next_keepalive = time.monotonic()
        stale_sent = False
        board_tripped = False
        while not stop.is_set():
            try:
                frames = self.client.frames()
            except DeviceDisconnected as exc:
                raise DeviceDisconnected(f"chassis {self.instance_id!r}: {exc}") from None
            for frame in frames:
                if frame.kind == p.STATUS:
                    try:
                        status = p.decode_status(frame)
                    except ProtocolError:
                        continue
                    if self.last_status is not None and status.board_ms == self.last_status.board_ms:
                        # the board's clock did not move: a frozen controller repeating its last frame
                        self.repeated_status += 1
                        if last_status.tick() > c.status_timeout_s:
                            raise DeviceTimeout(
                                f"chassis {self.instance_id!r} on {c.port!r}: STATUS frames repeat board time "
                                f"{status.board_ms} ms for {c.status_timeout_s:.1f} s (controller frozen?)"
                            )
                        continue
                    self.last_status = status
                    tripped = bool(status.flags & p.FLAG_WATCHDOG)
                    if tripped and not board_tripped and self._board_should_be_fed(time.monotonic()):
                        self._count_stop("board", clock.now(),
                                         f"the board's watchdog ({c.watchdog_ms} ms) stopped the tracks while the host "
                                         f"was commanding them (SET_SPEED lost, or keepalive_hz {c.keepalive_hz:g} too "
                                         f"slow for it)")
                    board_tripped = tripped
                    if status.flags & p.FLAG_ENCODERS_RESET:
                        self.odometry.reset_counts()
                    self.publish(self.odometry.update(status.board_ms, status.left_ticks, status.right_ticks,
                                                      clock.now(), c.frame_id))
                    last_status.reset()
            now = time.monotonic()
            if last_status.tick() > c.status_timeout_s:
                raise DeviceTimeout(
                    f"chassis {self.instance_id!r} on {c.port!r}: no STATUS frame for {c.status_timeout_s:.1f} s"
                )
            if now >= next_keepalive:
                next_keepalive = now + 1.0 / c.keepalive_hz
                fresh = self._command_time >= 0 and now - self._command_time <= c.command_timeout_s
                if fresh:
                    self.client.send(self._speed_frame(self._command))
                    stale_sent = False
                elif not stale_sent:
                    self.client.send(p.set_speed(0, 0))  # host watchdog: commands stopped coming
                    stale_sent = True
                    last = self._command
                    if self._command_time >= 0 and (last.left != 0.0 or last.right != 0.0):
                        self._count_stop("host", clock.now(),
                                         f"no track command for {c.command_timeout_s:g} s (last: left {last.left:.3f}, "
                                         f"right {last.right:.3f} m/s): watchdog stopped the tracks")

    def _count_stop(self, which: str, now: float, message: str) -> None:
        if which == "host":
            self.watchdog_stops += 1
        else:
            self.board_watchdog_stops += 1
        self.watchdog_times.append(round(now, 3))
        log.warning("chassis %r: %s at t = %.2f s", self.instance_id, message, now)


PLUGINS = [SerialChassis]
