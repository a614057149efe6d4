"""The sweep driver: plan, skip what is done, run the rest on an engine, write every result at once.

Written against ``concurrent.futures`` only (``submit`` and ``wait(FIRST_COMPLETED)``), so the same
loop drives a process pool, Ray or Dask. At most ``engine.capacity`` runs are in flight; a finished
run's result (or error record) is written by the driver the moment it arrives, atomically, so an
interrupted sweep (Ctrl-C, kill -9 of the driver, a lost worker) keeps everything that finished.

A crashed pool worker breaks a local process pool and fails every pending future. The runs in
flight then become *suspects*: the pool is rebuilt and each suspect runs again alone; a suspect
that breaks the pool while alone is the culprit and gets an error record (retried on the next
invocation like any failure); the innocent ones finish normally.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import platform
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trenchbot import __version__
from trenchbot.core.errors import ConfigError
from trenchbot.core.registry import PluginRegistry
from trenchbot.evaluation.engines import Engine, LocalEngine
from trenchbot.evaluation.plan import PlannedRun, plan_runs
from trenchbot.evaluation.progress import SweepProgress
from trenchbot.evaluation.spec import SweepSpec
from trenchbot.evaluation.store import ResultStore
from trenchbot.evaluation.worker import execute_run


@dataclass
class SweepOutcome:
    out_dir: Path
    planned: int = 0
    skipped: int = 0
    executed: int = 0
    succeeded: int = 0
    failed: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    engine: dict[str, Any] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def remaining(self) -> int:
        return self.planned - self.skipped - self.succeeded

    def as_dict(self) -> dict[str, Any]:
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in self.__dict__.items()}


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def describe_run(run: PlannedRun) -> str:
    parts = [f"{k}={v}" for k, v in run.point.items()]
    return " ".join([*parts, f"seed={run.seed}"]) + f" ({run.run_id[:10]})"


class Sweep:
    """One spec bound to one output folder."""

    def __init__(self, spec: SweepSpec, spec_path: Path | None, out_dir: Path,
                 registry: PluginRegistry | None = None) -> None:
        self.spec = spec
        self.spec_path = spec_path
        self.store = ResultStore(out_dir)
        self.registry = registry
        self._runs: list[PlannedRun] | None = None

    @property
    def runs(self) -> list[PlannedRun]:
        if self._runs is None:
            self._runs = plan_runs(self.spec, self.spec_path, self.registry)
        return self._runs

    def status(self) -> dict[str, list[PlannedRun]]:
        out: dict[str, list[PlannedRun]] = {"done": [], "failed": [], "missing": []}
        for run in self.runs:
            if self.store.has_result(run.run_id):
                out["done"].append(run)
            elif self.store.has_error(run.run_id):
                out["failed"].append(run)
            else:
                out["missing"].append(run)
        return out

    def write_manifest(self) -> None:
        if self.store.manifest_path.is_file():
            old = self.store.read_manifest()
            if old.get("suite") != self.spec.suite:
                raise ConfigError(
                    f"this folder holds suite {old.get('suite')!r}, not {self.spec.suite!r}: use another --out",
                    source=str(self.store.root))
        self.store.write_manifest({
            "format": 1,
            "suite": self.spec.suite,
            "description": self.spec.description,
            "task": self.spec.task,
            "spec_source": str(self.spec_path) if self.spec_path else None,
            "spec": self.spec.model_dump(mode="json"),
            "axes": self.spec.axis_names(),
            "seeds": self.spec.seed_list,
            "count": len(self.runs),
            "runs": [run.manifest_entry() for run in self.runs],
        })

    # ------------------------------------------------------------------ running

    def run(self, engine: Engine | None = None, *, progress: SweepProgress | None = None,
            retry_failed: bool = True, limit: int | None = None) -> SweepOutcome:
        """Run every planned run without a result. ``limit`` caps how many are started (for tests)."""
        engine = engine or LocalEngine()
        progress = progress or SweepProgress(self.spec.suite, quiet=True)
        t0 = time.perf_counter()
        self.store.root.mkdir(parents=True, exist_ok=True)
        self.write_manifest()
        todo = [r for r in self.runs if not self.store.has_result(r.run_id)]
        if not retry_failed:
            todo = [r for r in todo if not self.store.has_error(r.run_id)]
        if limit is not None:
            todo = todo[:limit]
        outcome = SweepOutcome(self.store.root, planned=len(self.runs), skipped=len(self.runs) - len(todo))
        commit = git_commit()
        progress.start(len(self.runs), outcome.skipped)
        session = {"event": "start", "session": f"{platform.node()}-{os.getpid()}-{time.time():.6f}",
                   "started_at": time.time(), "argv": sys.argv, "planned": outcome.planned,
                   "to_run": len(todo), "host": platform.node()}
        self.store.append_session(dict(session))  # a killed driver leaves this line without its "end"
        session["event"] = "end"
        try:
            if todo:
                with engine:
                    outcome.engine = engine.describe()
                    self._drive(engine, todo, outcome, progress, commit)
                    outcome.engine = engine.describe()
        except KeyboardInterrupt:
            outcome.interrupted = True
        finally:
            progress.close()
            outcome.wall_s = time.perf_counter() - t0
            session.update(finished_at=time.time(), wall_s=outcome.wall_s, executed=outcome.executed,
                           succeeded=outcome.succeeded, failed=outcome.failed,
                           interrupted=outcome.interrupted, engine=outcome.engine or engine.describe())
            self.store.append_session(session)
        return outcome

    def _drive(self, engine: Engine, todo: list[PlannedRun], outcome: SweepOutcome,
               progress: SweepProgress, commit: str | None) -> None:
        queue: deque[PlannedRun] = deque(todo)
        suspects: deque[PlannedRun] = deque()
        in_flight: dict[cf.Future[Any], PlannedRun] = {}
        pool_breaks = isinstance(engine, LocalEngine)
        attempts: dict[str, int] = {}

        def submit(run: PlannedRun) -> bool:
            params = run.job_params(self.store.artifact_dir(run.run_id))
            try:
                future = engine.submit(execute_run, self.spec.task, params)
            except Exception as exc:
                if pool_breaks and engine.is_lost_worker(exc):
                    return False  # broken before we saw it: the pending futures tell which runs
                raise
            in_flight[future] = run
            attempts[run.run_id] = attempts.get(run.run_id, 0) + 1
            return True

        while queue or suspects or in_flight:
            refused = False
            if suspects:
                if not in_flight:  # a suspect runs alone, so that a crash names the culprit
                    if submit(suspects[0]):
                        suspects.popleft()
                    else:
                        refused = True
            else:
                while queue and len(in_flight) < engine.capacity:
                    if not submit(queue[0]):
                        refused = True
                        break
                    queue.popleft()
            done, _ = cf.wait(list(in_flight), timeout=1.0, return_when=cf.FIRST_COMPLETED)
            lost: list[PlannedRun] = []
            alone = len(in_flight) == 1
            for future in done:
                run = in_flight.pop(future)
                try:
                    payload = future.result()
                except Exception as exc:
                    if engine.is_lost_worker(exc) and pool_breaks:
                        lost.append(run)
                        continue
                    payload = {"ok": False, "error_type": type(exc).__name__, "error_module": type(exc).__module__,
                               "message": str(exc), "expected": False, "lost_worker": engine.is_lost_worker(exc),
                               "traceback": ""}
                self._record(run, payload, outcome, progress, engine, commit, attempts[run.run_id])
            if lost:
                # the pool is broken: every other future fails too (or already holds its result)
                for future in cf.wait(list(in_flight), timeout=30).done:
                    run = in_flight.pop(future)
                    try:
                        self._record(run, future.result(), outcome, progress, engine, commit, attempts[run.run_id])
                    except Exception:
                        lost.append(run)
                for future, run in list(in_flight.items()):  # never answered: treat as lost too
                    in_flight.pop(future)
                    lost.append(run)
                engine.rebuild()
                if alone and len(lost) == 1:
                    culprit = lost[0]
                    self._record(culprit, {
                        "ok": False, "error_type": "WorkerCrashed", "error_module": "trenchbot.evaluation",
                        "message": "the worker process died while running this run alone "
                                   "(segfault, os._exit or killed by the OS)",
                        "expected": False, "lost_worker": True, "traceback": "",
                    }, outcome, progress, engine, commit, attempts[culprit.run_id])
                else:
                    suspects.extend(lost)
            elif refused and not in_flight:
                engine.rebuild()

    def _record(self, run: PlannedRun, payload: dict[str, Any], outcome: SweepOutcome, progress: SweepProgress,
                engine: Engine, commit: str | None, attempt: int) -> None:
        outcome.executed += 1
        now = time.time()
        if payload.get("ok"):
            result = {
                "run_id": run.run_id,
                "suite": self.spec.suite,
                "task": self.spec.task,
                "point": run.point,
                "seed": run.seed,
                "identity": run.identity,
                "metrics": payload["metrics"],
            }
            meta = {
                "run_id": run.run_id, "wall_s": payload.get("wall_s"), "host": payload.get("host"),
                "pid": payload.get("pid"), "started_at": payload.get("started_at"), "finished_at": now,
                "engine": engine.name, "git_commit": commit, "trenchbot": __version__,
                "python": platform.python_version(), "attempt_in_session": attempt,
            }
            self.store.write_result(run.run_id, result, meta)
            outcome.succeeded += 1
            progress.finished(True)
            return
        previous = self.store.read_error(run.run_id) or {}
        record = {
            "run_id": run.run_id, "point": run.point, "seed": run.seed,
            "error_type": payload.get("error_type"), "error_module": payload.get("error_module"),
            "message": payload.get("message"), "expected": payload.get("expected", False),
            "lost_worker": payload.get("lost_worker", False), "traceback": payload.get("traceback", ""),
            "host": payload.get("host"), "engine": engine.name, "failed_at": now, "git_commit": commit,
            "failures": int(previous.get("failures", 0)) + 1,
        }
        self.store.write_error(run.run_id, record)
        outcome.failed += 1
        outcome.failures.append(record)
        progress.finished(False, describe_run(run), f"{record['error_type']}: {record['message']}")
