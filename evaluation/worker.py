"""What runs on a worker: import the task, call it, return a small JSON-able payload.

The task contract (see docs/evaluation.md): a function ``task(params: dict) -> Mapping[str, value]``
found by its import path ``package.module:function``. ``params`` holds the run's resolved task
parameters plus ``seed`` (int), ``run_id`` (str), ``artifact_dir`` (str: a folder for recordings,
created on demand by the task) and, when the spec names a profile, ``profile`` (the resolved profile
as a dict; ``trenchbot.core.profile.validate_profile`` turns it back into a Profile). It returns
flat metrics: numbers, bools, strings or None. A task signals failure by raising (a
``TrenchbotError`` subclass for expected failures); the worker turns it into an error payload.

Workers never write result files: the driver does, so no shared file system is needed for results.
"""

from __future__ import annotations

import importlib
import math
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

from trenchbot.core.errors import ConfigError, TrenchbotError


def import_task(path: str) -> Callable[[dict[str, Any]], Mapping[str, Any]]:
    """``module:function`` -> the function. Raises ConfigError when it cannot be found."""
    module_name, _, func_name = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"cannot import task module {module_name!r}: {exc}", key_path="task") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise ConfigError(f"module {module_name!r} has no function {func_name!r}", key_path="task")
    return func  # type: ignore[no-any-return]


def _plain(value: Any, key: str) -> Any:
    """numpy scalars -> Python; non-finite floats -> None; anything else must be a JSON scalar."""
    if value is None or isinstance(value, (bool, str)):
        return value
    item = getattr(value, "item", None)
    if callable(item) and not isinstance(value, (int, float)):
        value = item()
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    raise TypeError(f"metric {key!r} has type {type(value).__name__}; metrics must be numbers, bools or strings")


def clean_metrics(metrics: Any) -> dict[str, Any]:
    if not isinstance(metrics, Mapping):
        raise TypeError(f"a task must return a mapping of metrics, got {type(metrics).__name__}")
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if not isinstance(key, str):
            raise TypeError(f"metric names must be strings, got {key!r}")
        out[key] = _plain(value, key)
    return out


def execute_run(task: str, params: dict[str, Any]) -> dict[str, Any]:
    """Run one task call; never raises for a failure of the task itself."""
    started = time.time()
    t0 = time.perf_counter()
    base: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid(), "started_at": started}
    try:
        func = import_task(task)
        metrics = clean_metrics(func(params))
    except Exception as exc:
        base.update(
            ok=False,
            wall_s=time.perf_counter() - t0,
            error_type=type(exc).__name__,
            error_module=type(exc).__module__,
            expected=isinstance(exc, TrenchbotError),
            message=str(exc),
            traceback=traceback.format_exc(limit=20),
        )
        return base
    base.update(ok=True, wall_s=time.perf_counter() - t0, metrics=metrics)
    return base


# --------------------------------------------------------------------------- process-pool workers


def _die_with_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(70)


def worker_init() -> None:
    """Initializer of local pool workers: exit when the driver dies, even by kill -9.

    ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` where Linux offers it, plus a thread that watches the
    parent pid (a process pool worker otherwise blocks forever on its call queue).
    """
    parent = os.getppid()
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except Exception:
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(70)
    threading.Thread(target=_die_with_parent, args=(parent,), name="trenchbot-parent-watch", daemon=True).start()
