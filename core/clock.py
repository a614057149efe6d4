"""Clocks: simulated (bench; deterministic, as fast as the CPU allows) and wall (robot)."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the runtime and plugins need of time."""

    simulated: bool

    def now(self) -> float:
        """Current time in seconds."""
        ...

    def sleep_until(self, t: float) -> None:
        """Block (wall clock) or jump (simulated clock) to time ``t``."""
        ...


class SimulatedClock:
    """Time advances only when the runtime says so: the same run twice gives the same stamps."""

    simulated = True

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    def now(self) -> float:
        return self._now

    def sleep_until(self, t: float) -> None:
        if t > self._now:
            self._now = float(t)


class WallClock:
    """Monotonic wall time, counted from the clock's creation."""

    simulated = False

    def __init__(self) -> None:
        self._start = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._start

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)
