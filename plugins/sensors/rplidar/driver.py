"""The ``rplidar`` device plugin: an RPLIDAR A2 on a serial port, as 720-slot LaserScans in base_link.

Bring-up follows the A2 manual (hardware.md 1.9): STOP and flush, GET_INFO, GET_HEALTH (RESET on a
protection stop, then ask again), choose the motor control (SET_MOTOR_PWM when the accessory board
says so, else the DTR line, tolerating ports where DTR cannot be set), start the motor, start a
standard or legacy express scan. A background thread decodes the stream (resynchronising on
garbage and bad checksums), assembles revolutions and queues LaserScans. If the port goes away
(USB adapter unplugged) it reopens it until ``reconnect_timeout_s`` and then restarts the scan;
past that, ``read`` raises :class:`~trenchbot.core.errors.DeviceDisconnected` naming the port.
If no revolution arrives within ``no_data_timeout_s`` it checks the health, restarts the scan once,
and then raises :class:`~trenchbot.core.errors.DeviceTimeout`.
"""

from __future__ import annotations

import math
import threading
import time
from typing import ClassVar, Literal

from pydantic import Field
from trenchbot.core.errors import DeviceDisconnected, DeviceError, DeviceNotFound, DeviceTimeout
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.client import RplidarClient
from trenchbot.plugins.sensors.rplidar.revolution import RevolutionAssembler, revolution_to_scan
from trenchbot.plugins.sensors.serial_link import SerialLink
from trenchbot.plugins.sensors.threaded import ObservedTimer, ThreadedDevice


class RplidarDevice(ThreadedDevice):
    """Slamtec RPLIDAR A2 over a serial port: standard or express scans -> 720-slot LaserScan (base_link)."""

    name: ClassVar[str] = "rplidar"

    class Config(PluginConfig):
        port: str = Field("/dev/ttyUSB0", description="serial port (CP210x adapter)")
        baudrate: int = Field(115200, description="A2M8: 115200, A2M12: 256000 (ignored on a pty)")
        mode: Literal["standard", "express"] = Field("standard", description="SCAN (0x81) or legacy EXPRESS (0x82)")
        motor_control: Literal["auto", "pwm", "dtr", "none"] = Field(
            "auto", description="auto: PWM if GET_ACC_BOARD_FLAG says so, else DTR"
        )
        motor_pwm: int = Field(p.DEFAULT_MOTOR_PWM, ge=1, le=p.MAX_MOTOR_PWM)
        motor_spinup_s: float = Field(0.5, ge=0, description="wait after starting the motor (legacy SDK: 500 ms)")
        reset_settle_s: float = Field(2.0, ge=0, description="wait after RESET before flushing the boot text")
        response_timeout_s: float = Field(1.0, gt=0)
        no_data_timeout_s: float = Field(2.0, gt=0, description="no revolution this long: health check, restart")
        reconnect: bool = True
        reconnect_timeout_s: float = Field(10.0, ge=0, description="how long to wait for an unplugged port")
        frame: Literal["base_link", "laser"] = Field(
            "base_link", description="base_link: moved by robot.sensors.lidar; laser: the lidar's own frame"
        )
        range_min: float = Field(0.15, ge=0)
        range_max: float = Field(12.0, gt=0)
        min_points: int = Field(30, ge=1, description="revolutions with fewer measurements are dropped")

    config: Config

    def on_configure(self) -> None:
        self._init_worker_state()
        self.link: SerialLink | None = None
        self.client: RplidarClient | None = None
        self.info: p.DeviceInfo | None = None
        self.health: p.Health | None = None
        self.motor_mode = "none"
        self.revolutions = 0
        self.reconnects = 0
        self.restarts = 0
        self._open()

    # ------------------------------------------------------------------ session

    def _open(self) -> None:
        c = self.config
        link = SerialLink(c.port, c.baudrate, timeout=0.05, what=f"lidar {self.instance_id!r} (rplidar)")
        self.link = link
        client = RplidarClient(link, timeout=c.response_timeout_s, reset_settle_s=c.reset_settle_s)
        self.client = client
        try:
            client.stop()
            self.info = client.get_info()
            self.health = client.ensure_healthy()
        except DeviceTimeout as exc:
            raise DeviceTimeout(f"lidar {self.instance_id!r}: no RPLIDAR answers on {c.port!r} ({exc})") from None
        if self.health.status == p.STATUS_ERROR:
            raise DeviceError(
                f"lidar {self.instance_id!r} on {c.port!r}: health is 'error' (code 0x{self.health.error_code:04X}) "
                "even after RESET"
            )
        if c.motor_control == "auto":
            self.motor_mode = "pwm" if client.supports_pwm() else "dtr"
        else:
            self.motor_mode = c.motor_control

    def _motor(self, run: bool) -> None:
        client = self.client
        if client is None:
            return
        if self.motor_mode == "pwm":
            client.set_motor_pwm(self.config.motor_pwm if run else 0)
        if self.motor_mode in ("dtr", "pwm"):
            client.set_motor_dtr(run)  # Skoltech does both; a pty refuses DTR, which is fine

    def _start_scan(self) -> None:
        assert self.client is not None
        self._motor(True)
        if self.config.motor_spinup_s:
            time.sleep(self.config.motor_spinup_s)
        self.client.start_scan(self.config.mode)

    def on_activate(self) -> None:
        self._start_scan()
        self.start_worker()

    def on_deactivate(self) -> None:
        self.stop_worker()
        self._halt()

    def _halt(self) -> None:
        """STOP, wait, motor off (SDK 2.x order); quietly, since the port may already be gone."""
        if self.client is None:
            return
        try:
            self.client.stop(settle_s=0.01)
            self._motor(False)
        except DeviceError:
            pass

    def on_close(self) -> None:
        self.stop_worker()
        if getattr(self, "link", None) is not None:
            assert self.link is not None
            self.link.close()
            self.link = None

    # ------------------------------------------------------------------ worker

    def run_worker(self, stop: threading.Event) -> None:
        c = self.config
        mount = self.context.robot.mount("lidar")
        if c.frame == "base_link":
            xy, yaw, frame_id = (mount.x, mount.y), math.radians(mount.yaw_deg), "base_link"
        else:
            xy, yaw, frame_id = (0.0, 0.0), 0.0, "laser"
        assembler = RevolutionAssembler("start" if c.mode == "standard" else "wrap", min_points=c.min_points)
        clock = self.context.clock
        last_data = ObservedTimer(max_step=0.25)  # since the last revolution (reads wait 0.05 s)
        last_start: float | None = None
        retried = False
        while not stop.is_set():
            try:
                assert self.client is not None
                measurements = self.client.read_measurements()
            except DeviceDisconnected as exc:
                self._reconnect(stop, exc)
                assembler.reset()
                last_data.reset()
                last_start = None
                continue
            now = clock.now()
            for rev in assembler.feed(measurements, now):
                period = rev.first_stamp - last_start if last_start is not None else rev.last_stamp - rev.first_stamp
                last_start = rev.first_stamp
                self.publish(
                    revolution_to_scan(
                        rev,
                        stamp=rev.first_stamp,
                        scan_time=max(period, 0.0),
                        mount_xy=xy,
                        mount_yaw=yaw,
                        frame_id=frame_id,
                        range_min=c.range_min,
                        range_max=c.range_max,
                    )
                )
                self.revolutions += 1
                last_data.reset()
                retried = False
            if last_data.tick() > c.no_data_timeout_s:
                if retried:
                    raise DeviceTimeout(
                        f"lidar {self.instance_id!r} on {c.port!r}: no revolution for {c.no_data_timeout_s:.1f} s "
                        "(motor stopped? cable?), even after restarting the scan"
                    )
                retried = True
                self.restarts += 1
                self._restart_scan()
                assembler.reset()
                last_data.reset()

    def _restart_scan(self) -> None:
        assert self.client is not None
        self.client.stop()
        self.health = self.client.ensure_healthy()
        self._start_scan()

    def _reconnect(self, stop: threading.Event, cause: DeviceError) -> None:
        c = self.config
        if self.link is not None:
            self.link.close()
        if not c.reconnect:
            raise cause
        deadline = time.monotonic() + c.reconnect_timeout_s
        last: DeviceError = cause
        while not stop.is_set():
            if time.monotonic() > deadline:
                raise DeviceDisconnected(
                    f"lidar {self.instance_id!r}: port {c.port!r} went away and did not come back within "
                    f"{c.reconnect_timeout_s:.1f} s ({last})"
                )
            try:
                self._open()
                self._start_scan()
                self.reconnects += 1
                return
            except (DeviceNotFound, DeviceDisconnected, DeviceTimeout) as exc:
                last = exc
                if self.link is not None:
                    self.link.close()
                stop.wait(0.1)


PLUGINS = [RplidarDevice]
