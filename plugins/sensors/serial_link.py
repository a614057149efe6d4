"""The serial transport shared by the serial drivers (RPLIDAR, chassis): pyserial behind typed errors.

Every failure of the port becomes a :class:`~trenchbot.core.errors.DeviceError` naming the port:
``DeviceNotFound`` when it cannot be opened, ``DeviceDisconnected`` when it goes away while open
(a USB adapter pulled out, the far end of a pseudo-terminal closed). Modem-control lines (DTR/RTS)
are optional: pseudo-terminals and some adapters refuse the ioctl (hardware.md 1.10), so
:meth:`SerialLink.set_dtr` reports whether it worked instead of raising.
"""

from __future__ import annotations

import contextlib
import os
import time

import serial
from trenchbot.core.errors import DeviceDisconnected, DeviceNotFound, DeviceTimeout


class SerialLink:
    """One open serial port. ``read`` returns what arrived within ``timeout`` (maybe nothing)."""

    def __init__(self, port: str, baudrate: int = 115200, *, timeout: float = 0.05, what: str = "device") -> None:
        self.port = port
        self.baudrate = baudrate
        self.what = what
        try:
            self._serial = serial.Serial(
                port=port,
                baudrate=baudrate,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                timeout=timeout,
                write_timeout=1.0,
                rtscts=False,
                dsrdtr=False,
                xonxoff=False,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceNotFound(f"{what}: cannot open serial port {port!r}: {_reason(exc)}") from None

    @property
    def is_open(self) -> bool:
        return bool(self._serial.is_open)

    def read(self, size: int = 4096) -> bytes:
        """Up to ``size`` bytes: what is waiting, else what arrives within the port timeout."""
        try:
            waiting = self._serial.in_waiting
            data: bytes = self._serial.read(max(1, min(size, waiting)) if waiting else 1)
            if data and waiting == 0:
                more = self._serial.in_waiting
                if more:
                    data += self._serial.read(min(size - 1, more))
            return data
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError / AttributeError: pyserial after close() from another thread
            raise DeviceDisconnected(f"{self.what}: serial port {self.port!r} went away: {_reason(exc)}") from None

    def read_exactly(self, size: int, timeout: float) -> bytes:
        """Exactly ``size`` bytes or :class:`DeviceTimeout` after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        buf = bytearray()
        while len(buf) < size:
            if time.monotonic() > deadline:
                raise DeviceTimeout(
                    f"{self.what} on {self.port!r} did not answer: {len(buf)} of {size} bytes in {timeout:.2f} s"
                )
            buf += self.read(size - len(buf))
        return bytes(buf)

    def write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
            self._serial.flush()
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            raise DeviceDisconnected(f"{self.what}: cannot write to {self.port!r}: {_reason(exc)}") from None

    def flush_input(self, settle_s: float = 0.0) -> int:
        """Discard input (after waiting ``settle_s`` for bytes in flight); returns how many bytes went."""
        if settle_s > 0:
            time.sleep(settle_s)
        dropped = 0
        try:
            while True:
                waiting = self._serial.in_waiting
                if not waiting:
                    break
                dropped += len(self._serial.read(waiting))
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            raise DeviceDisconnected(f"{self.what}: serial port {self.port!r} went away: {_reason(exc)}") from None
        return dropped

    def set_dtr(self, asserted: bool) -> bool:
        """Drive DTR; False (never an exception) where the port has no modem lines (ptys, some adapters)."""
        try:
            self._serial.dtr = asserted
            return True
        except (serial.SerialException, OSError, ValueError):
            return False

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing a vanished port must not fail
            self._serial.close()


def _reason(exc: BaseException) -> str:
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code > 0:
        return os.strerror(code)
    text = str(exc) or type(exc).__name__
    return text.splitlines()[0]
