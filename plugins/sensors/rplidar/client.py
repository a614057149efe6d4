"""Request/response with an RPLIDAR over a serial link (the sequencing of hardware.md 1.7 and 1.9).

Used by the ``rplidar`` device plugin and by ``trenchbot probe lidar``. Single responses are found
by scanning the input for the ``A5 5A`` descriptor, so stale scan nodes left by a killed process
do not break GET_INFO (SkoltechRobotics/rplidar#34); but every session still starts with STOP and
an input flush.
"""

from __future__ import annotations

from trenchbot.core.errors import DeviceTimeout, ProtocolError
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.serial_link import SerialLink
from trenchbot.plugins.sensors.threaded import ObservedTimer


class RplidarClient:
    """Synchronous RPLIDAR commands over one open :class:`SerialLink`."""

    def __init__(self, link: SerialLink, *, timeout: float = 1.0, reset_settle_s: float = 2.0) -> None:
        self.link = link
        self.timeout = timeout
        self.reset_settle_s = reset_settle_s
        self._pending = bytearray()
        self.dtr_works: bool | None = None

    # ------------------------------------------------------------------ plain commands

    def send(self, request: bytes) -> None:
        self.link.write(request)

    def stop(self, settle_s: float = 0.005) -> None:
        """STOP, then discard the bytes still in flight (hardware.md 1.9)."""
        self.send(p.encode_request(p.CMD_STOP))
        self.link.flush_input(settle_s)
        self._pending.clear()

    def reset(self) -> None:
        """RESET, wait for the boot text to pass, flush it."""
        self.send(p.encode_request(p.CMD_RESET))
        self.link.flush_input(self.reset_settle_s)
        self._pending.clear()

    def set_motor_pwm(self, pwm: int) -> None:
        self.send(p.motor_pwm_request(pwm))

    def set_motor_dtr(self, run: bool) -> bool:
        """A1-style motor line: DTR asserted = stop. False where the port has no DTR (ptys)."""
        ok = self.link.set_dtr(not run)
        self.dtr_works = ok
        return ok

    # ------------------------------------------------------------------ single responses

    def _descriptor(self, timeout: float, what: str) -> p.Descriptor:
        waited = ObservedTimer(max_step=0.25)  # time this thread could not run is not the lidar's fault
        buf = self._pending
        while True:
            start = buf.find(bytes((p.SYNC, p.SYNC2)))
            if start < 0:
                keep = 1 if buf and buf[-1] == p.SYNC else 0
                del buf[: len(buf) - keep]
            elif len(buf) - start >= p.DESCRIPTOR_SIZE:
                descriptor = p.decode_descriptor(bytes(buf[start : start + p.DESCRIPTOR_SIZE]))
                del buf[: start + p.DESCRIPTOR_SIZE]
                return descriptor
            if waited.tick() > timeout:
                raise DeviceTimeout(f"RPLIDAR on {self.link.port!r} did not answer {what} within {timeout:.1f} s")
            buf += self.link.read()

    def _payload(self, size: int, timeout: float, what: str) -> bytes:
        waited = ObservedTimer(max_step=0.25)
        buf = self._pending
        while len(buf) < size:
            if waited.tick() > timeout:
                raise DeviceTimeout(
                    f"RPLIDAR on {self.link.port!r}: {what} reply truncated ({len(buf)} of {size} bytes)"
                )
            buf += self.link.read(size - len(buf))
        data = bytes(buf[:size])
        del buf[:size]
        return data

    def request(self, cmd: int, expected: p.Descriptor, what: str, payload: bytes = b"") -> bytes:
        self._pending.clear()
        self.link.flush_input()
        self.send(p.encode_request(cmd, payload))
        descriptor = self._descriptor(self.timeout, what)
        p.expect_descriptor(descriptor, expected, what)
        return self._payload(expected.size, self.timeout, what)

    def get_info(self) -> p.DeviceInfo:
        return p.decode_device_info(self.request(p.CMD_GET_INFO, p.DESCRIPTOR_INFO, "GET_INFO"))

    def get_health(self) -> p.Health:
        return p.decode_health(self.request(p.CMD_GET_HEALTH, p.DESCRIPTOR_HEALTH, "GET_HEALTH"))

    def get_sample_rate(self) -> tuple[int, int]:
        return p.decode_sample_rate(self.request(p.CMD_GET_SAMPLERATE, p.DESCRIPTOR_SAMPLE_RATE, "GET_SAMPLERATE"))

    def supports_pwm(self) -> bool:
        """GET_ACC_BOARD_FLAG bit 0; False when the unit does not answer (no accessory board)."""
        try:
            flag = p.decode_acc_board_flag(
                self.request(p.CMD_GET_ACC_BOARD_FLAG, p.DESCRIPTOR_ACC_BOARD_FLAG, "GET_ACC_BOARD_FLAG", b"\0\0\0\0")
            )
        except (DeviceTimeout, ProtocolError):
            self.link.flush_input()
            return False
        return bool(flag & 1)

    def ensure_healthy(self) -> p.Health:
        """GET_HEALTH; on a protection stop, RESET and ask again (hardware.md 1.9 step 1)."""
        health = self.get_health()
        if health.status == p.STATUS_ERROR:
            self.reset()
            health = self.get_health()
        return health

    # ------------------------------------------------------------------ scanning

    def start_scan(self, mode: str = "standard") -> p.NodeDecoder | p.CapsuleDecoder:
        """Send SCAN or legacy EXPRESS_SCAN, check the descriptor; returns the stream decoder to feed."""
        self._pending.clear()
        self.link.flush_input()
        if mode == "standard":
            self.send(p.encode_request(p.CMD_SCAN))
            expected, decoder = p.DESCRIPTOR_SCAN, p.NodeDecoder()
        elif mode == "express":
            self.send(p.express_scan_request(0))
            expected, decoder = p.DESCRIPTOR_EXPRESS, p.CapsuleDecoder()
        else:
            raise ValueError(f"scan mode must be 'standard' or 'express', got {mode!r}")
        descriptor = self._descriptor(self.timeout, f"{mode} scan start")
        p.expect_descriptor(descriptor, expected, f"{mode} scan start")
        self.decoder = decoder
        return decoder

    decoder: p.NodeDecoder | p.CapsuleDecoder | None = None

    def read_measurements(self) -> list[p.Measurement]:
        """What the scan stream brought since the last call (waits at most the port timeout)."""
        if self.decoder is None:
            raise ProtocolError("RPLIDAR: read_measurements before start_scan")
        data = bytes(self._pending) + self.link.read()
        self._pending.clear()
        return self.decoder.feed(data)
