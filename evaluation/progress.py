"""Progress of a sweep: a rich bar on a terminal, a log line every N runs otherwise."""

from __future__ import annotations

import sys
import time
from typing import IO, Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class SweepProgress:
    """Told about every finished run by the driver; never affects results."""

    def __init__(self, label: str, *, stream: IO[str] | None = None, bar: bool | None = None,
                 log_every: int | None = None, quiet: bool = False) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.use_bar = (self.stream.isatty() if bar is None else bar) and not quiet
        self.log_every = log_every
        self.total = self.done = self.failed = self.skipped = 0
        self._t0 = time.perf_counter()
        self._progress: Progress | None = None
        self._task: Any = None
        self._console = Console(file=self.stream, stderr=self.stream is sys.stderr)

    def start(self, total: int, skipped: int) -> None:
        self.total, self.skipped = total, skipped
        self._t0 = time.perf_counter()
        todo = total - skipped
        if self.log_every is None:
            self.log_every = max(1, todo // 10)
        self.line(f"{self.label}: {total} runs planned, {skipped} already done, {todo} to run")
        if self.use_bar and todo:
            self._progress = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[failed]} failed"), TimeElapsedColumn(), TimeRemainingColumn(),
                console=self._console, transient=False,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.label, total=todo, failed=0)

    def line(self, text: str) -> None:
        if self.quiet:
            return
        if self._progress is not None:
            self._progress.console.print(text, highlight=False, markup=False)
        else:
            print(text, file=self.stream, flush=True)

    def finished(self, ok: bool, description: str = "", error: str = "") -> None:
        self.done += 1
        if not ok:
            self.failed += 1
            self.line(f"failed: {description}: {error}")
        if self._progress is not None:
            self._progress.update(self._task, advance=1, failed=self.failed)
        elif self.log_every and (self.done % self.log_every == 0 or self.done == self.total - self.skipped):
            elapsed = time.perf_counter() - self._t0
            todo = self.total - self.skipped
            eta = elapsed / self.done * (todo - self.done) if self.done else 0.0
            self.line(f"{self.label}: {self.done}/{todo} runs finished ({self.failed} failed), "
                      f"{elapsed:.1f} s elapsed, about {eta:.0f} s left")

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
