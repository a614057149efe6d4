"""Crash-safe result files: write a temporary file beside the target, fsync it, rename it over the target.

A reader (or a run killed half-way through a write) sees either the old file or the new one, never a
truncated mix: the data is written to ``.NAME.XXXX.tmp`` in the target's folder, flushed and fsync'ed,
moved over ``NAME`` with :func:`os.replace` (atomic on POSIX within one file system), and the folder
is fsync'ed so that the rename itself survives a power cut. A failure while writing removes the
temporary file and leaves the old ``NAME`` as it was.

- :func:`atomic_write_text`, :func:`atomic_write_bytes`: the whole content at once;
- :func:`atomic_open`: a file object for writers that stream (``csv``, ``numpy.savez``); the target
  is replaced only when the ``with`` block ends without an exception;
- :func:`atomic_savefig`: a matplotlib figure.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Literal, overload

_UMASK = os.umask(0)
os.umask(_UMASK)


def fsync_dir(folder: str | os.PathLike[str]) -> None:
    """fsync a folder so that a rename inside it is on disk (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


@overload
def atomic_open(path: str | os.PathLike[str], mode: Literal["w"] = "w", *,
                encoding: str = "utf-8", newline: str | None = None) -> contextlib.AbstractContextManager[IO[str]]: ...


@overload
def atomic_open(path: str | os.PathLike[str], mode: Literal["wb"], *,
                encoding: str = "utf-8", newline: str | None = None) -> contextlib.AbstractContextManager[IO[bytes]]: ...


def atomic_open(path: str | os.PathLike[str], mode: Literal["w", "wb"] = "w", *, encoding: str = "utf-8",
                newline: str | None = None) -> contextlib.AbstractContextManager[Any]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it replaces ``path`` atomically.

    ``mode`` is ``"w"`` (text, ``encoding`` and ``newline`` as :func:`open`) or ``"wb"``. The parent
    folder is created. An exception inside the block removes the temporary file, leaves ``path`` as
    it was and propagates.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', not {mode!r}")
    return _atomic_open(Path(path), mode, encoding, newline)


@contextlib.contextmanager
def _atomic_open(path: Path, mode: str, encoding: str, newline: str | None) -> Iterator[Any]:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are ordinary files
        if mode == "wb":
            fh: IO[Any] = os.fdopen(fd, "wb")
        else:
            fh = os.fdopen(fd, "w", encoding=encoding, newline=newline)
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Replace ``path`` with ``data`` atomically (temporary file, fsync, rename, fsync of the folder)."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> Path:
    """Replace ``path`` with ``text`` atomically (temporary file, fsync, rename, fsync of the folder)."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def tree_size(folder: str | os.PathLike[str]) -> int:
    """Bytes in the regular files under ``folder`` (links not followed; 0 for a missing folder)."""
    total = 0
    for root, _dirs, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                st = os.lstat(os.path.join(root, name))
                if stat.S_ISREG(st.st_mode):
                    total += st.st_size
    return total


def format_size(n: int) -> str:
    """``n`` bytes as ``"27.4 MB"`` (decimal units, as ``du --si``)."""
    value = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if value < 1000 or unit == "GB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    return f"{value:.1f} GB"  # pragma: no cover


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """``fig.savefig(path, **kwargs)`` through :func:`atomic_open` (format from the suffix unless given)."""
    fmt = kwargs.pop("format", None) or Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format=fmt, **kwargs)
    return Path(path)


def output_size_line(folder: str | os.PathLike[str]) -> str:
    """``"wrote 27.4 MB to runs/bench (operator.rrd 25.1 MB)"``: a run folder's size and its largest file."""
    largest: tuple[int, str] = (0, "")
    for root, _dirs, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                st = os.lstat(os.path.join(root, name))
                if stat.S_ISREG(st.st_mode) and st.st_size > largest[0]:
                    largest = (st.st_size, name)
    line = f"wrote {format_size(tree_size(folder))} to {os.fspath(folder)}"
    return line + (f" ({largest[1]} {format_size(largest[0])})" if largest[1] else "")
