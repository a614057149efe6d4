"""A simulated serial device on a pseudo-terminal, with injectable faults.

Subclasses implement the device's side of a real protocol byte for byte: ``on_bytes`` gets what the
host wrote, ``on_tick`` runs every ``tick_s`` to stream data, and ``emit`` / ``emit_frame`` write
to the host through the fault injector. The host opens :attr:`PtyFake.port` with pyserial exactly
as it would open ``/dev/ttyUSB0``.

Gotchas handled here (hardware.md 1.10): both pty ends are put in raw mode (else the line
discipline eats 0x0D/0x0A/0x11), the baud rate means nothing on a pty (subclasses pace their own
output), and ptys have no modem lines (drivers must tolerate that).

Faults come two ways. :class:`Faults` (``fake.faults``) holds rates that apply all the time:
per-byte corruption, stray bytes, random garbage between frames, bad checksums, truncated frames,
silence. The ``faults`` argument is a schedule (:mod:`trenchbot.core.faults`, seeded from
``seed``): ``silence`` (nothing sent, requests unanswered), ``garbage`` (each byte sent replaced at
the spec's ``rate``), ``disconnect`` (the pty closes, so the host's reads fail as when a USB adapter
is pulled out, and a fresh pty comes back under the same ``link`` after ``for_s``, the device at
power-on) and ``freeze`` (every frame the device would send is replaced by the last ones it sent
before, old content and stamps included), timed from :meth:`PtyFake.start`. :meth:`PtyFake.unplug`
and :meth:`PtyFake.replug` do the same as ``disconnect`` by hand.

The ``link`` symlink is the fake's own: :meth:`PtyFake.start` refuses a path that already exists
(:class:`~trenchbot.core.errors.ConfigError` naming it) instead of replacing it, and the link is
removed when the fake stops, is unplugged, or the process exits.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import os
import select
import threading
import time
import tty
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import ConfigError
from trenchbot.core.faults import FaultSchedule, FaultSpec


@dataclass
class Faults:
    """What to do wrong. Rates are probabilities: per byte for ``corrupt_rate`` (the byte is XORed with
    a random non-zero value) and ``stray_rate`` (a random byte is inserted before it, as line noise
    that a UART reads as an extra character), else per frame."""

    corrupt_rate: float = 0.0
    garbage_rate: float = 0.0
    garbage_max: int = 16
    bad_checksum_rate: float = 0.0
    truncate_rate: float = 0.0
    stray_rate: float = 0.0
    silent: bool = False

    def clear(self) -> None:
        self.corrupt_rate = self.garbage_rate = self.bad_checksum_rate = self.truncate_rate = 0.0
        self.stray_rate = 0.0
        self.silent = False


#: links made by fakes of this process, removed at exit if their fake was not stopped
_LIVE_LINKS: weakref.WeakSet[PtyFake] = weakref.WeakSet()


@atexit.register
def _remove_live_links() -> None:
    for fake in list(_LIVE_LINKS):
        fake._remove_link()


class PtyFake:
    """Base of the pty fakes: pty lifecycle, I/O thread, output queue, fault injection."""

    what = "fake device"
    #: bytes the fake holds for a host that does not read (older ones are dropped)
    max_backlog = 1 << 18

    def __init__(
        self,
        *,
        link: str | Path | None = None,
        seed: int = 0,
        tick_s: float = 0.002,
        faults: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = Path(link) if link is not None else None
        self.faults = Faults()
        self.rng = np.random.default_rng(seed)
        self.schedule = FaultSchedule(faults, rng=np.random.default_rng((seed, 0xFA17)), where="faults")
        self.tick_s = tick_s
        self.received = bytearray()
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._link_target: str | None = None  # what our link points to, while it exists
        self._out = bytearray()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = False
        self._gen = 0  # which start() the running I/O thread belongs to
        self._orphans: list[tuple[int | None, int | None]] = []  # pty ends left to an ending I/O thread
        self.plugged = False
        self.clock = clock  # the faults schedule's time source (tests may pass their own)
        self._t_start: float | None = None
        self.fault_now: FaultSpec | None = None
        self._fault_disconnected = False
        self._recent_frames: deque[bytes] = deque(maxlen=1)
        self._frozen: list[bytes] = []
        self._frozen_next = 0
        self.fault_counts = {"silence": 0, "garbage": 0, "disconnect": 0, "freeze": 0, "reconnects": 0}

    def set_freeze_frames(self, count: int) -> None:
        """How many of the last frames a ``freeze`` fault repeats (one message's worth)."""
        self._recent_frames = deque(self._recent_frames, maxlen=max(1, count))

    # ------------------------------------------------------------------ lifecycle

    @property
    def port(self) -> str:
        """What the host opens: the ``link`` path if given, else the pty slave's /dev/pts/N."""
        return str(self.link) if self.link is not None else self._slave_name

    @property
    def stream_time(self) -> float:
        """Seconds of ``clock`` since the first :meth:`start` (or first offline use): the ``faults`` schedule's time."""
        if self._t_start is None:
            self._t_start = self.clock()
        return self.clock() - self._t_start

    def start(self) -> PtyFake:
        with self._lock:
            if self.plugged:
                return self
            if self._t_start is None:
                self._t_start = self.clock()
            self._open_pty()
            self._running = True
            self._gen += 1
            gen = self._gen
        self._thread = threading.Thread(target=self._run, args=(gen,), name=f"{type(self).__name__}-pty", daemon=True)
        self._thread.start()
        return self

    def _open_pty(self) -> None:
        """A fresh pty (raw, non-blocking master), the ``link`` to it, the device at power-on. Under the lock."""
        master, slave = os.openpty()
        try:
            tty.setraw(master)
            tty.setraw(slave)
            os.set_blocking(master, False)
            name = os.ttyname(slave)
            if self.link is not None:
                self._make_link(name)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self._master, self._slave, self._slave_name = master, slave, name
        self._out.clear()
        self.plugged = True
        self.on_plug()

    def _make_link(self, target: str) -> None:
        assert self.link is not None
        try:
            self.link.symlink_to(target)
        except FileExistsError:
            kind = ("a symlink to " + os.readlink(self.link)) if self.link.is_symlink() else (
                "a directory" if self.link.is_dir() else "a file")
            raise ConfigError(
                f"{self.link} already exists ({kind}); a fake never replaces a path it did not create: "
                "remove it or choose another link", source=str(self.link)) from None
        except OSError as exc:
            raise ConfigError(f"cannot create the link {self.link}: {exc.strerror}", source=str(self.link)) from None
        self._link_target = target
        _LIVE_LINKS.add(self)

    def _remove_link(self) -> None:
        """Remove the link if it is still the one this fake made (never anything put there since)."""
        link, target = self.link, self._link_target
        self._link_target = None
        _LIVE_LINKS.discard(self)
        if link is None or target is None:
            return
        with contextlib.suppress(OSError):
            if link.is_symlink() and os.readlink(link) == target:
                link.unlink()

    def _close_pty(self, *, detach: bool = False) -> None:
        """Close both pty ends (the host's reads fail) and remove the link. Under the lock.

        ``detach``: the I/O thread may still be inside a system call on these descriptors; leave
        them to it to close when it ends, so that their numbers are not reused under it (a new pty
        would get them, and the old thread would read the new host's bytes).
        """
        pair = (self._master, self._slave)
        if detach:
            self._orphans.append(pair)
        else:
            _close_fds(pair)
        self._master = self._slave = None
        self._remove_link()
        self.plugged = False

    def unplug(self) -> None:
        """Pull the cable: close the pty (host reads fail) and remove the ``link``."""
        with self._lock:
            self._running = False
            self._gen += 1  # the I/O thread ends at its next turn
        thread = self._thread
        current = thread is threading.current_thread()
        if thread is not None and not current:
            thread.join(timeout=2.0)
        self._thread = None
        with self._lock:
            self._close_pty(detach=thread is not None and (current or thread.is_alive()))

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

    @property
    def sending(self) -> bool:
        """Whether what the device emits now reaches the host as new data (no silence, freeze or disconnect)."""
        spec = self.fault_now
        return not self.faults.silent and (spec is None or spec.kind == "garbage")

    def emit(self, data: bytes) -> None:
        """Queue bytes to the host, through the faults (see the module docstring)."""
        f = self.faults
        spec = self.fault_now
        if f.silent or not data or (spec is not None and spec.kind != "garbage"):
            return  # silence and disconnect send nothing; a frozen device repeats frames (emit_frame) only
        self._queue(data)

    def _queue(self, data: bytes) -> None:
        f = self.faults
        out = bytearray(data)
        if f.corrupt_rate > 0:
            hits = np.nonzero(self.rng.random(len(out)) < f.corrupt_rate)[0]
            for i in hits:
                out[i] ^= int(self.rng.integers(1, 256))
        if f.stray_rate > 0:
            hits = np.nonzero(self.rng.random(len(out)) < f.stray_rate)[0]
            for i in hits[::-1]:  # from the end, so that earlier positions stay valid
                out.insert(int(i), int(self.rng.integers(0, 256)))
        if f.garbage_rate > 0 and self.rng.random() < f.garbage_rate:
            garbage = self.rng.integers(0, 256, int(self.rng.integers(1, f.garbage_max + 1)), dtype=np.uint8)
            out = bytearray(garbage.tobytes()) + out
        spec = self.fault_now
        if spec is not None and spec.kind == "garbage":
            out = bytearray(self.schedule.corrupt_bytes(bytes(out), spec.rate))
        with self._lock:
            self._out += out
            if len(self._out) > self.max_backlog:  # like a UART: what the host does not read is lost
                # down to 3/4 of the limit, so that a fake streaming to a host that does not read
                # moves its backlog once per max_backlog / 4 bytes, not once per frame
                del self._out[: len(self._out) - self.max_backlog * 3 // 4]

    def emit_frame(self, frame: bytes, checksum_at: int | None = None) -> None:
        """Queue one protocol frame, with frame-level faults (bad checksum at ``checksum_at``, truncation).

        During a ``freeze`` fault the frame is replaced by the next of the frames sent before it.
        """
        spec = self.fault_now
        if spec is not None and spec.kind == "freeze":
            if self._frozen and not self.faults.silent:
                self._queue(self._frozen[self._frozen_next % len(self._frozen)])
                self._frozen_next += 1
            return
        if spec is not None and spec.kind != "garbage":
            return
        self._recent_frames.append(bytes(frame))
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

    # ------------------------------------------------------------------ scheduled faults

    def _apply_schedule(self) -> None:
        """Enter or leave the scheduled fault of the moment. Under the lock, on the I/O thread (or offline,
        where a ``disconnect`` only keeps data back, as there is no pty to close)."""
        if not self.schedule:
            return
        spec = self.schedule.active(self.stream_time)
        if spec is self.fault_now:
            return
        old, self.fault_now = self.fault_now, spec
        if spec is not None:
            self.fault_counts[spec.kind] += 1
            if spec.kind == "freeze":
                self._frozen, self._frozen_next = list(self._recent_frames), 0
            elif spec.kind == "disconnect" and self._running:
                self._close_pty()
                self._fault_disconnected = True
        if old is not None and old.kind == "disconnect" and self._fault_disconnected:
            self._fault_disconnected = False
            self._open_pty()
            self.fault_counts["reconnects"] += 1

    # ------------------------------------------------------------------ the I/O thread

    def _run(self, gen: int) -> None:
        try:
            self._serve(gen)
        finally:
            with self._lock:
                orphans, self._orphans = self._orphans, []
            for pair in orphans:
                _close_fds(pair)

    def _serve(self, gen: int) -> None:
        next_tick = time.monotonic()
        while True:
            with self._lock:
                if not self._running or self._gen != gen:
                    return  # unplugged or stopped: a later start() has its own thread
                self._apply_schedule()
                master = self._master
                want_write = bool(self._out)
            if master is None:
                if not self._fault_disconnected:
                    return
                time.sleep(self.tick_s)  # unplugged by a fault: wait for it to end
                continue
            timeout = max(0.0, next_tick - time.monotonic())
            try:
                readable, writable, _ = select.select([master], [master] if want_write else [], [], timeout)
            except (OSError, ValueError):
                if self._fault_disconnected or self._master != master:
                    continue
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
                    elif self._fault_disconnected or self._master != master:
                        continue
                    else:
                        return
                if data:
                    with self._lock:
                        if self._master != master or self._gen != gen:
                            continue  # the pty went away meanwhile: these bytes were for the old one
                        self.received += data
                        if self.sending or (self.fault_now is not None and self.fault_now.kind == "freeze"):
                            self.on_bytes(data)
            if writable:
                self._flush(master)
            now = time.monotonic()
            if now >= next_tick:
                with self._lock:
                    if self._running and self._gen == gen and self._master is not None:
                        self.on_tick(now)
                next_tick = max(next_tick + self.tick_s, now)

    def _flush(self, master: int) -> None:
        with self._lock:
            if not self._out or self._master != master:
                return
            try:
                written = os.write(master, bytes(self._out[:4096]))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._out.clear()
                return
            del self._out[:written]


def _close_fds(pair: tuple[int | None, int | None]) -> None:
    for fd in pair:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)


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
