"""A simulated serial device on a pseudo-terminal, with injectable faults.

Subclasses implement the device's side of a real protocol byte for byte: ``on_bytes`` gets what the
host wrote, ``on_tick`` runs every ``tick_s`` to stream data, and ``emit`` / ``emit_frame`` write
to the host through the fault injector. The host opens :attr:`PtyFake.port` with pyserial exactly
as it would open ``/dev/ttyUSB0``.

Gotchas handled here (hardware.md 1.10): both pty ends are put in raw mode (else the line
discipline eats 0x0D/0x0A/0x11), the baud rate means nothing on a pty (subclasses pace their own
output), and ptys have no modem lines (drivers must tolerate that).

Faults (:class:`Faults`): per-byte corruption, random garbage between frames, bad checksums,
truncated frames, silence (the device answers nothing), and unplugging: :meth:`PtyFake.unplug`
closes the pty, so the host's next read fails as when a USB adapter is pulled out, and
:meth:`PtyFake.replug` brings a new pty back under the same ``link`` path.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Faults:
    """What to do wrong. Rates are probabilities (per byte for ``corrupt_rate``, else per frame)."""

    corrupt_rate: float = 0.0
    garbage_rate: float = 0.0
    garbage_max: int = 16
    bad_checksum_rate: float = 0.0
    truncate_rate: float = 0.0
    silent: bool = False

    def clear(self) -> None:
        self.corrupt_rate = self.garbage_rate = self.bad_checksum_rate = self.truncate_rate = 0.0
        self.silent = False


class PtyFake:
    """Base of the pty fakes: pty lifecycle, I/O thread, output queue, fault injection."""

    what = "fake device"
    #: bytes the fake holds for a host that does not read (older ones are dropped)
    max_backlog = 1 << 18

    def __init__(self, *, link: str | Path | None = None, seed: int = 0, tick_s: float = 0.002) -> None:
        self.link = Path(link) if link is not None else None
        self.faults = Faults()
        self.rng = np.random.default_rng(seed)
        self.tick_s = tick_s
        self.received = bytearray()
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._out = bytearray()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = False
        self.plugged = False

    # ------------------------------------------------------------------ lifecycle

    @property
    def port(self) -> str:
        """What the host opens: the ``link`` path if given, else the pty slave's /dev/pts/N."""
        return str(self.link) if self.link is not None else self._slave_name

    def start(self) -> PtyFake:
        with self._lock:
            if self.plugged:
                return self
            master, slave = os.openpty()
            tty.setraw(master)
            tty.setraw(slave)
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            self._slave_name = os.ttyname(slave)
            if self.link is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.link.unlink()
                self.link.symlink_to(self._slave_name)
            self._out.clear()
            self.plugged = True
            self._running = True
            self.on_plug()
        self._thread = threading.Thread(target=self._run, name=f"{type(self).__name__}-pty", daemon=True)
        self._thread.start()
        return self

    def unplug(self) -> None:
        """Pull the cable: close the pty (host reads fail) and remove the ``link``."""
        self._running = False
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        self._thread = None
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None
            if self.link is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.link.unlink()
            self.plugged = False

    def replug(self) -> PtyFake:
        """Plug back in: a fresh pty under the same ``link`` path, device state reset to power-on."""
        self.unplug()
        return self.start()

    def stop(self) -> None:
        self.unplug()

    close = stop

    def __enter__(self) -> PtyFake:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ for subclasses

    def on_plug(self) -> None:
        """Called (under the lock) when the device powers up: reset the protocol state."""

    def on_bytes(self, data: bytes) -> None:
        """The host wrote ``data``."""

    def on_tick(self, now: float) -> None:
        """Called every ``tick_s`` with ``time.monotonic()``; stream data from here."""

    def emit(self, data: bytes) -> None:
        """Queue bytes to the host, through per-byte corruption and garbage injection."""
        f = self.faults
        if f.silent or not data:
            return
        out = bytearray(data)
        if f.corrupt_rate > 0:
            hits = np.nonzero(self.rng.random(len(out)) < f.corrupt_rate)[0]
            for i in hits:
                out[i] ^= int(self.rng.integers(1, 256))
        if f.garbage_rate > 0 and self.rng.random() < f.garbage_rate:
            garbage = self.rng.integers(0, 256, int(self.rng.integers(1, f.garbage_max + 1)), dtype=np.uint8)
            out = bytearray(garbage.tobytes()) + out
        with self._lock:
            self._out += out
            if len(self._out) > self.max_backlog:  # like a UART: what the host does not read is lost
                del self._out[: len(self._out) - self.max_backlog]

    def emit_frame(self, frame: bytes, checksum_at: int | None = None) -> None:
        """Queue one protocol frame, with frame-level faults (bad checksum at ``checksum_at``, truncation)."""
        f = self.faults
        out = bytearray(frame)
        if checksum_at is not None and f.bad_checksum_rate > 0 and self.rng.random() < f.bad_checksum_rate:
            out[checksum_at] ^= int(self.rng.integers(1, 256))
        if f.truncate_rate > 0 and len(out) > 1 and self.rng.random() < f.truncate_rate:
            out = out[: int(self.rng.integers(1, len(out)))]
        self.emit(bytes(out))

    def pending_output(self) -> int:
        with self._lock:
            return len(self._out)

    # ------------------------------------------------------------------ the I/O thread

    def _run(self) -> None:
        next_tick = time.monotonic()
        while self._running:
            master = self._master
            if master is None:
                return
            with self._lock:
                want_write = bool(self._out)
            timeout = max(0.0, next_tick - time.monotonic())
            try:
                readable, writable, _ = select.select([master], [master] if want_write else [], [], timeout)
            except (OSError, ValueError):
                return
            if readable:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno == errno.EIO:  # no host has the port open right now
                        data = b""
                        time.sleep(self.tick_s)
                    else:
                        return
                if data:
                    self.received += data
                    if not self.faults.silent:
                        with self._lock:
                            self.on_bytes(data)
            if writable:
                self._flush(master)
            now = time.monotonic()
            if now >= next_tick:
                with self._lock:
                    if self._running:
                        self.on_tick(now)
                next_tick = max(next_tick + self.tick_s, now)

    def _flush(self, master: int) -> None:
        with self._lock:
            if not self._out:
                return
            try:
                written = os.write(master, bytes(self._out[:4096]))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._out.clear()
                return
            del self._out[:written]


class DriverWithOwnFake:
    """Mixin for a serial driver plugin that brings up its own fake device on a pty (``*-fake-pty``).

    Put it first in the bases (``class XFakePty(DriverWithOwnFake, XDriver)``) and implement
    ``start_fake()``: the fake is started before the driver configures, its pty becomes the driver's
    port, and it is stopped after the driver closes.
    """

    fake: PtyFake | None = None

    def start_fake(self) -> PtyFake:
        raise NotImplementedError

    def on_configure(self) -> None:
        self.fake = self.start_fake()
        self.config.port = self.fake.port  # type: ignore[attr-defined]
        super().on_configure()  # type: ignore[misc]

    def on_close(self) -> None:
        super().on_close()  # type: ignore[misc]
        if self.fake is not None:
            self.fake.stop()
