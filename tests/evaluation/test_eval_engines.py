"""The same spec on Ray and on Dask gives the same result files as the process pool; no process is left.

Skipped when the optional extras are absent (pip install "ray[default]" / "dask[distributed]").
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from eval_helpers import children_of, wait_gone, workers_of
from trenchbot.evaluation.engines import DaskEngine, InlineEngine, RayEngine
from trenchbot.evaluation.progress import SweepProgress
from trenchbot.evaluation.runner import Sweep
from trenchbot.evaluation.spec import load_spec


def result_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "results").glob("*/*.json"))
            if not p.name.endswith((".meta.json", ".error.json"))}


class Watch(SweepProgress):
    """Records which processes existed while runs were finishing (so the cleanup check is not vacuous)."""

    def __init__(self, probe) -> None:
        super().__init__("test", quiet=True)
        self.probe = probe
        self.seen: set[int] = set()

    def finished(self, ok: bool, description: str = "", error: str = "") -> None:
        super().finished(ok, description, error)
        self.seen |= self.probe()


def run(path: Path, out: Path, engine, progress=None):
    spec, p = load_spec(path)
    return Sweep(spec, p, out).run(engine, progress=progress)


def _procs_matching(*needles: bytes) -> set[int]:
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as fh:
                    cmd = fh.read()
            except OSError:
                continue
            if any(n in cmd for n in needles):
                found.add(int(entry))
    return found


@pytest.fixture
def reference(write_spec, tmp_path):
    path = write_spec(params={"fail_seeds": [2]})
    out = tmp_path / "inline"
    outcome = run(path, out, InlineEngine())
    assert (outcome.succeeded, outcome.failed) == (8, 4)
    return path, result_files(out)


@pytest.mark.slow
def test_ray_gives_identical_results_and_shuts_down(reference, tmp_path):
    pytest.importorskip("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    path, expected = reference
    ray_needles = (b"raylet", b"gcs_server", b"ray::", b"default_worker.py", b"dashboard", b"runtime_env")
    before = _procs_matching(*ray_needles)
    engine = RayEngine(workers=2)
    out = tmp_path / "ray"
    watch = Watch(lambda: _procs_matching(*ray_needles) - before)
    outcome = run(path, out, engine, watch)
    assert (outcome.succeeded, outcome.failed) == (8, 4)
    assert {f["error_type"] for f in outcome.failures} == {"SyntheticFailure"}
    assert result_files(out) == expected
    import ray

    assert not ray.is_initialized()
    assert len(watch.seen) >= 3, "expected Ray's raylet, GCS and workers while running"
    left = wait_gone(_procs_matching(*ray_needles) - before, timeout=20)
    assert not left, f"Ray left processes behind: {sorted(left)}"


@pytest.mark.slow
def test_dask_gives_identical_results_and_shuts_down(reference, tmp_path):
    pytest.importorskip("distributed")
    path, expected = reference
    before = children_of(os.getpid())
    out = tmp_path / "dask"
    engine = DaskEngine(workers=2)
    watch = Watch(lambda: workers_of(os.getpid()) - before)
    outcome = run(path, out, engine, watch)
    assert (outcome.succeeded, outcome.failed) == (8, 4)
    assert result_files(out) == expected
    assert len(watch.seen) >= 2, "expected two Dask worker processes while running"
    deadline = time.monotonic() + 15
    while workers_of(os.getpid()) - before and time.monotonic() < deadline:
        time.sleep(0.1)
    left = workers_of(os.getpid()) - before
    assert not wait_gone(left, timeout=1), f"Dask left processes behind: {sorted(left)}"


@pytest.mark.slow
def test_dask_by_address_leaves_the_cluster_running(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    path, expected = reference
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        outcome = run(path, tmp_path / "remote", DaskEngine(address=cluster.scheduler_address))
        assert (outcome.succeeded, outcome.failed) == (8, 4)
        assert result_files(tmp_path / "remote") == expected
        with distributed.Client(cluster.scheduler_address, timeout=10) as client:  # still serving
            assert sum(client.nthreads().values()) == 1
    finally:
        cluster.close()
