"""Execution engines behind one ``concurrent.futures`` interface: ``submit(fn, *args) -> Future``.

- ``local`` (default): a ``ProcessPoolExecutor`` (spawned workers that die with the driver). When a
  worker crashes, the pool is broken and every pending future fails with ``BrokenProcessPool``;
  the runner then calls :meth:`Engine.rebuild` and resubmits.
- ``inline``: runs each call in the driver process when it is submitted (debugging, tiny sweeps).
- ``ray``: Ray tasks (``pip install "ray[default]"``); a local instance or ``--address``.
- ``dask``: ``dask.distributed`` (``pip install "dask[distributed]"``); a ``LocalCluster`` or
  ``--address`` of a running scheduler.

Every engine is a context manager whose exit shuts down what it started and leaves no process
behind: pool workers are terminated, a Ray instance it started is shut down (a cluster it only
connected to is left running), a Dask client is closed and its local cluster stopped.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.worker import worker_init

ENGINES = ("local", "inline", "ray", "dask")

log = logging.getLogger("trenchbot.evaluation")


class Engine:
    """Base: a started engine hands out futures; ``capacity`` is how many runs may be in flight."""

    name = "base"
    capacity = 1

    def __enter__(self) -> Engine:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(cancel=exc[0] is not None)

    def start(self) -> None:
        raise NotImplementedError

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        raise NotImplementedError

    def is_lost_worker(self, exc: BaseException) -> bool:
        """True when ``exc`` says the worker process died (the run may be innocent)."""
        return False

    def rebuild(self) -> None:
        """Replace a broken pool (only the local engine needs this)."""

    def shutdown(self, *, cancel: bool) -> None:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "capacity": self.capacity}


class InlineEngine(Engine):
    name = "inline"

    def start(self) -> None:
        pass

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        future: cf.Future[Any] = cf.Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:
            future.set_exception(exc)
        return future

    def shutdown(self, *, cancel: bool) -> None:
        pass


class LocalEngine(Engine):
    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.capacity = max(1, workers or os.cpu_count() or 1)
        self._pool: cf.ProcessPoolExecutor | None = None
        self.rebuilds = 0

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # spawn, not fork: the driver runs threads (rich's refresher) and forking them is unsafe
        return cf.ProcessPoolExecutor(
            max_workers=self.capacity, mp_context=multiprocessing.get_context("spawn"), initializer=worker_init
        )

    def start(self) -> None:
        self._pool = self._new_pool()

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        assert self._pool is not None, "engine not started"
        return self._pool.submit(fn, *args)

    def is_lost_worker(self, exc: BaseException) -> bool:
        return isinstance(exc, BrokenProcessPool)

    def rebuild(self) -> None:
        self._kill_pool()
        self._pool = self._new_pool()
        self.rebuilds += 1

    def worker_pids(self) -> list[int]:
        procs = getattr(self._pool, "_processes", None) or {}
        return [p.pid for p in procs.values() if p.pid is not None]

    def _kill_pool(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=5)
        with contextlib.suppress(Exception):  # a pool whose workers we killed may complain; it is gone
            pool.shutdown(wait=True)

    def shutdown(self, *, cancel: bool) -> None:
        if cancel:
            self._kill_pool()
        elif self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "capacity": self.capacity, "pool_rebuilds": self.rebuilds}


class RayEngine(Engine):
    """Ray tasks. Starts a local instance unless ``address`` is given (then it only connects)."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError('the ray engine needs Ray: pip install "ray[default]"', key_path="--engine") from None
        self._ray = ray
        self.workers = workers
        self.address = address
        self._owns_init = False
        self._refs: dict[cf.Future[Any], Any] = {}
        self._remote: Any = None

    def start(self) -> None:
        ray = self._ray
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": logging.WARNING}
            if self.address:
                kwargs["address"] = self.address
            else:
                kwargs["num_cpus"] = max(1, self.workers or os.cpu_count() or 1)
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ConfigError(f"cannot connect to Ray at {self.address!r}: {exc}", key_path="--address") from None
            self._owns_init = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = max(1, min(self.workers, cpus) if self.workers else cpus)
        from trenchbot.evaluation.worker import execute_run

        # worker deaths are retried by Ray; exceptions from task code are returned as payloads
        self._remote = ray.remote(num_cpus=1, max_retries=2)(execute_run)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        from trenchbot.evaluation.worker import execute_run

        remote = self._remote if fn is execute_run else self._ray.remote(num_cpus=1)(fn)
        ref = remote.remote(*args)
        future: cf.Future[Any] = ref.future()
        self._refs[future] = ref
        future.add_done_callback(lambda f: self._refs.pop(f, None))
        return future

    def shutdown(self, *, cancel: bool) -> None:
        for ref in list(self._refs.values()):
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owns_init:
            self._ray.shutdown()
            self._owns_init = False

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "capacity": self.capacity, "address": self.address or "local"}


class DaskEngine(Engine):
    """dask.distributed. Starts a LocalCluster (one thread per worker process) unless ``address``."""

    name = "dask"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import distributed
        except ImportError:
            raise ConfigError('the dask engine needs Dask: pip install "dask[distributed]"',
                              key_path="--engine") from None
        self._distributed = distributed
        self.workers = workers
        self.address = address
        self._cluster: Any = None
        self._client: Any = None
        self._executor: Any = None

    def start(self) -> None:
        d = self._distributed
        if self.address:
            try:
                self._client = d.Client(self.address, timeout=10)
            except OSError as exc:
                raise ConfigError(f"cannot connect to Dask at {self.address!r}: {exc}", key_path="--address") from None
        else:
            n = max(1, self.workers or os.cpu_count() or 1)
            # threads_per_worker=1: CPU-bound Python in threads stalls the worker's event loop
            self._cluster = d.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
            self._client = d.Client(self._cluster)
        threads = sum(self._client.nthreads().values()) or 1
        self.capacity = max(1, min(self.workers, threads) if self.workers else threads)
        # pure=False: identical calls must not be merged into one
        self._executor = self._client.get_executor(pure=False)

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        future: cf.Future[Any] = self._executor.submit(fn, *args)
        return future

    def is_lost_worker(self, exc: BaseException) -> bool:
        return type(exc).__name__ == "KilledWorker"

    def shutdown(self, *, cancel: bool) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = self._executor = None
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            cluster.close()

    def describe(self) -> dict[str, Any]:
        return {"engine": self.name, "capacity": self.capacity, "address": self.address or "local"}


def make_engine(name: str, *, workers: int | None = None, address: str | None = None) -> Engine:
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}", key_path="--workers")
    if name == "local":
        if address:
            raise ConfigError("the local engine takes no --address (use ray or dask)", key_path="--address")
        return LocalEngine(workers)
    if name == "inline":
        return InlineEngine()
    if name == "ray":
        return RayEngine(workers, address)
    if name == "dask":
        return DaskEngine(workers, address)
    raise ConfigError(f"unknown engine {name!r} (engines: {', '.join(ENGINES)})", key_path="--engine")
