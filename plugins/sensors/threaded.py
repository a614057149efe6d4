"""Base of the hardware drivers: a background thread reads the device, ``read(until)`` drains its queue.

The worker thread (``run_worker``) publishes stamped messages; ``read`` returns those stamped at or
before ``until`` in order. When the worker dies with an error, the messages it queued are still
returned, then the next ``read`` raises that error (always a
:class:`~trenchbot.core.errors.DeviceError`), so the runtime stops with the device's own message.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

from trenchbot.core.errors import DeviceError, TrenchbotError
from trenchbot.core.kinds import Device
from trenchbot.core.messages import Message, stamp_of


class ObservedTimer:
    """How long a polling loop has waited, counting each step between two :meth:`tick` calls as at most
    ``max_step`` seconds.

    Drivers time out devices that stop talking. Time during which the polling thread itself did not
    run (a loaded machine, another thread holding the GIL) is not evidence against the device: a
    real device's bytes wait in the kernel, and an in-process fake stood still with the driver. So a
    step longer than ``max_step`` (a few polling periods) counts as ``max_step``; a device that is
    really silent is still declared dead after the timeout of polling that saw nothing.
    """

    def __init__(self, max_step: float, clock: Callable[[], float] = time.monotonic) -> None:
        if max_step <= 0:
            raise ValueError("max_step must be positive")
        self.max_step = max_step
        self.clock = clock
        self.reset()

    def reset(self) -> None:
        self.elapsed = 0.0
        self._last = self.clock()

    def tick(self) -> float:
        """Add the time since the last call (at most ``max_step``); returns the total."""
        now = self.clock()
        self.elapsed += min(now - self._last, self.max_step)
        self._last = now
        return self.elapsed


class ThreadedDevice(Device):
    """A device read on a background thread (see the module docstring)."""

    #: messages kept for a runtime that does not read (oldest dropped first)
    queue_limit = 2000

    def _init_worker_state(self) -> None:
        if not hasattr(self, "_queue"):
            self._queue: deque[Message] = deque()
            self._qlock = threading.Lock()
            self._stop_event = threading.Event()
            self._thread: threading.Thread | None = None
            self._error: DeviceError | None = None
            self.dropped_messages = 0

    # ------------------------------------------------------------------ worker side

    def run_worker(self, stop: threading.Event) -> None:
        """Read the device until ``stop`` is set; call :meth:`publish` for every message."""
        raise NotImplementedError

    def publish(self, message: Message) -> None:
        with self._qlock:
            self._queue.append(message)
            if len(self._queue) > self.queue_limit:
                self._queue.popleft()
                self.dropped_messages += 1

    def start_worker(self) -> None:
        self._init_worker_state()
        self._stop_event.clear()
        self._error = None
        self._thread = threading.Thread(target=self._worker_main, name=f"trenchbot-{self.instance_id}", daemon=True)
        self._thread.start()

    def stop_worker(self, timeout: float = 3.0) -> None:
        self._init_worker_state()
        self._stop_event.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        self._thread = None

    def _worker_main(self) -> None:
        try:
            self.run_worker(self._stop_event)
        except TrenchbotError as exc:
            self._error = exc if isinstance(exc, DeviceError) else DeviceError(f"{self.instance_id}: {exc}")
        except Exception as exc:  # a driver bug must still reach the runtime as a device error
            self._error = DeviceError(f"{self.instance_id} ({self.name}): {type(exc).__name__}: {exc}")

    @property
    def worker_alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ runtime side

    def read(self, until: float) -> Sequence[Message]:
        self._init_worker_state()
        out: list[Message] = []
        with self._qlock:
            while self._queue and stamp_of(self._queue[0]) <= until:
                out.append(self._queue.popleft())
        if not out and self._error is not None:
            raise self._error
        return out

    def on_deactivate(self) -> None:
        self.stop_worker()

    def on_close(self) -> None:
        self.stop_worker()
