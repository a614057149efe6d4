"""Shared by the rerun observers: loopback-only live serving, the web viewer, periodic flushes, repair.

Live serving: a ``GrpcServerSink`` bound to ``bind`` (127.0.0.1 by default) beside the file sink.
rerun's in-process ``rr.serve_web_viewer`` listens on every interface whatever the bind setting, so
the browser viewer is the ``rerun`` CLI shipped in the wheel instead (``rerun --serve-web --bind BIND
--web-viewer-port PORT URL``, a child process that ends with this one). A bind address that is not a
loopback address prints a warning: neither server has authentication.

A killed run leaves an ``.rrd`` without its footer (``rerun rrd verify``: "Missing RRD footer"):
:func:`repair_recording` rewrites it with ``rerun rrd optimize --continue-on-error`` (every complete
message kept, the torn tail dropped, a footer written) and checks the result with ``rerun rrd verify``.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import ipaddress
import os
import re
import shutil
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trenchbot.core.fileio import fsync_dir

RRD_MAGIC = b"RRF2"  # the first bytes of an RRD stream (rerun 0.41)
NO_AUTH_WARNING = ("%s: serving the live stream on %s, which is not a loopback address: the stream has no "
                   "authentication, anyone who can reach this machine on port %s can watch it")


def normalise_bind(value: str) -> str:
    """A bind address as an IP address (``localhost`` -> 127.0.0.1); ValueError (for a config validator) else."""
    text = str(value).strip()
    if text.lower() == "localhost":
        return "127.0.0.1"
    try:
        return str(ipaddress.ip_address(text.strip("[]")))
    except ValueError:
        raise ValueError(f"{value!r} is not an IP address (127.0.0.1: this machine only; 0.0.0.0: every "
                         "interface, without authentication)") from None


def is_loopback(bind: str) -> bool:
    """Whether ``bind`` (an IP address or ``localhost``) only listens on this machine."""
    if bind.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(bind.strip("[]")).is_loopback
    except ValueError:
        return False


def rerun_cli() -> str | None:
    """Path of the ``rerun`` binary (the one in the rerun-sdk wheel first, then ``PATH``)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).parent / "rerun"
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    return shutil.which("rerun")


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: the child gets SIGTERM when the process that started it dies (kill -9 included)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _port_open(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    target = "::1" if host == "::" else "127.0.0.1" if host == "0.0.0.0" else host
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex((target, port)) == 0


def _port_free(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


class WebViewer:
    """The rerun web viewer as a child process, listening on ``bind:port`` and showing ``url``."""

    def __init__(self, bind: str, port: int, url: str, *, log: Any, timeout_s: float = 20.0) -> None:
        cli = rerun_cli()
        if cli is None:
            raise RuntimeError("the rerun CLI (from rerun-sdk) was not found")
        self.bind, self.port, self.url = bind, port, url
        self.address = f"http://{'[' + bind + ']' if ':' in bind else bind}:{port}"
        self._log = log
        self.proc = subprocess.Popen(
            [cli, "--serve-web", "--bind", bind, "--web-viewer-port", str(port), url],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            preexec_fn=_die_with_parent if os.name == "posix" else None,
        )
        self._tail: list[str] = []
        threading.Thread(target=self._drain, name="rerun-web-viewer-log", daemon=True).start()
        deadline = time.monotonic() + timeout_s
        while not _port_open(bind, port):
            if self.proc.poll() is not None:
                time.sleep(0.1)
                raise RuntimeError(f"rerun web viewer exited ({self.proc.returncode}): "
                                   + (self._tail[-1] if self._tail else "no output"))
            if time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"rerun web viewer not listening on {bind}:{port} after {timeout_s:g} s")
            time.sleep(0.05)

    def _drain(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            text = line.rstrip()
            self._tail = [*self._tail[-19:], text]
            self._log.debug("rerun web viewer: %s", text)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


@dataclass
class LiveServer:
    """The live view of one recording stream: gRPC server sink (and web viewer) on ``bind``."""

    sink: Any
    url: str
    web: WebViewer | None

    @property
    def web_url(self) -> str | None:
        return self.web.address if self.web is not None else None


def serve(rr: Any, *, who: str, bind: str, grpc_port: int, web_port: int | None, log: Any,
          memory_limit: str = "1GiB") -> LiveServer:
    """Start the gRPC server sink on ``bind:grpc_port`` and, with ``web_port``, the web viewer on ``bind``.

    The caller puts ``.sink`` in ``set_sinks`` beside its file sink. A non-loopback ``bind`` logs the
    no-authentication warning. A web viewer that does not start is a warning (gRPC stays up).
    """
    if not is_loopback(bind):
        log.warning(NO_AUTH_WARNING, who, bind, grpc_port if web_port is None else f"{grpc_port} and {web_port}")
    if not _port_free(bind, grpc_port):  # the sink would start and fail in the background, silently
        raise RuntimeError(f"port {grpc_port} on {bind} is in use")
    sink = rr.GrpcServerSink(bind_ip=bind, port=grpc_port, server_memory_limit=memory_limit)
    url = str(sink.uri)
    web = None
    if web_port is not None:
        try:
            web = WebViewer(bind, web_port, url, log=log)
        except Exception as exc:
            log.warning("%s: web viewer not started: %s (connect with `rerun --connect %s`)", who, exc, url)
    return LiveServer(sink=sink, url=url, web=web)


def serve_or_record_only(rr: Any, *, who: str, bind: str, grpc_port: int, web_port: int | None,
                         log: Any) -> LiveServer | None:
    """:func:`serve`, logging where to connect; ``None`` (a warning: the run records only) when it cannot."""
    try:
        live = serve(rr, who=who, bind=bind, grpc_port=grpc_port, web_port=web_port, log=log)
    except Exception as exc:  # a busy port must not stop the run
        log.warning("%s: cannot serve on %s: %s; recording only", who, bind, exc)
        return None
    log.info("%s: %s (gRPC %s; `rerun --connect %s`)", who, live.web_url or "no web viewer", live.url, live.url)
    return live


class Flusher:
    """Flush a recording stream at most every ``every_s`` seconds of wall time (0: never)."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self._last = time.monotonic()

    def maybe(self, rec: Any) -> bool:
        if self.every_s <= 0:
            return False
        now = time.monotonic()
        if now - self._last < self.every_s:
            return False
        self._last = now
        rec.flush()
        return True


# ---------------------------------------------------------------------------------------- repair


@dataclass
class RepairResult:
    path: Path
    status: str  # "ok" (verified as it was), "repaired", "failed", "skipped" (no rerun CLI)
    detail: str = ""
    bytes_before: int = 0
    bytes_after: int = 0


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ""


def verify_recording(path: str | Path, *, timeout_s: float = 300.0) -> tuple[bool, str]:
    """``rerun rrd verify PATH``: (passed, its last line of output)."""
    cli = rerun_cli()
    if cli is None:
        return False, "the rerun CLI (from rerun-sdk) was not found"
    out = subprocess.run([cli, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=timeout_s)
    text = out.stdout + out.stderr
    failed = [line for line in text.splitlines() if str(path) in line and "verified" not in line]
    return out.returncode == 0, (failed[0] if failed and out.returncode else _last_line(text))


def repair_recording(path: str | Path, *, timeout_s: float = 600.0) -> RepairResult:
    """Make ``path`` pass ``rerun rrd verify``: a killed run's file is rewritten in place (atomically).

    Leaves a file that verifies untouched ("ok"); otherwise writes ``rerun rrd optimize
    --continue-on-error`` into a temporary file beside it, verifies that, and moves it over ``path``
    ("repaired"). Nothing is replaced when the rewrite does not verify ("failed", with rerun's message).
    """
    path = Path(path)
    cli = rerun_cli()
    if cli is None:
        return RepairResult(path, "skipped", "the rerun CLI (from rerun-sdk) was not found")
    size = path.stat().st_size
    ok, detail = verify_recording(path, timeout_s=timeout_s)
    if ok:
        return RepairResult(path, "ok", detail, size, size)
    with open(path, "rb") as fh:
        magic = fh.read(len(RRD_MAGIC))
    if magic != RRD_MAGIC:
        return RepairResult(path, "failed", f"{detail}; not an RRD file (starts {magic!r}, not {RRD_MAGIC!r})",
                            size, size)
    tmp = path.with_name(f".{path.name}.repair.rrd")
    try:
        out = subprocess.run([cli, "rrd", "optimize", "--continue-on-error", str(path), "-o", str(tmp)],
                             capture_output=True, text=True, timeout=timeout_s)
        if out.returncode != 0 or not tmp.is_file():
            return RepairResult(path, "failed", f"{detail}; rerun rrd optimize: {_last_line(out.stderr)}", size, size)
        counted = re.search(r"Chunk count ([^-]+?) ->", out.stderr)  # "6 199": digits grouped by spaces
        if counted is None or int(re.sub(r"\D", "", counted.group(1)) or 0) == 0:
            return RepairResult(path, "failed", f"{detail}; no complete chunk to keep", size, size)
        fixed, why = verify_recording(tmp, timeout_s=timeout_s)
        if not fixed:
            return RepairResult(path, "failed", f"{detail}; the rewrite does not verify either: {why}", size, size)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
        return RepairResult(path, "repaired", detail, size, path.stat().st_size)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def repair_recordings(folder: str | Path) -> list[RepairResult]:
    """:func:`repair_recording` on every ``*.rrd`` under a run's output folder."""
    return [repair_recording(p) for p in sorted(Path(folder).rglob("*.rrd")) if not p.name.startswith(".")]


def repair_report(folder: str | Path) -> list[str]:
    """:func:`repair_recordings` as lines for ``trenchbot report`` (files that verified as they were: none)."""
    lines = []
    for fix in repair_recordings(folder):
        if fix.status == "repaired":
            lines.append(f"recording: {fix.path} repaired ({fix.detail}; {fix.bytes_before} -> {fix.bytes_after} "
                         "bytes, `rerun rrd verify` passes)")
        elif fix.status != "ok":
            lines.append(f"recording: {fix.path} {fix.status}: {fix.detail}")
    return lines
