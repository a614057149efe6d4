"""Helpers for the evaluation harness tests: synthetic specs and process bookkeeping."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

SYNTHETIC_TASK = "trenchbot.evaluation.synthetic:run_synthetic"


def synthetic_spec(**changes: Any) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "suite": "synthetic",
        "description": "harness test",
        "task": SYNTHETIC_TASK,
        "params": {},
        "axes": {"method": ["baseline", "proposed"], "difficulty": [1.0, 2.0]},
        "seeds": {"count": 3},
        "metrics": [
            {"name": "time_s", "unit": "s", "better": "lower"},
            {"name": "length_m", "unit": "m"},
            {"name": "success"},
        ],
        "report": {"method": "method", "rows": ["difficulty"]},
    }
    if "axes" in changes and "report" not in changes:
        changes["report"] = {}
    spec.update(changes)
    return spec


def children_of(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc), zombies excluded."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="utf-8") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] == "Z":
            continue
        parents[int(entry)] = int(fields[1])
    out: set[int] = set()
    frontier = {pid}
    while frontier:
        nxt = {child for child, parent in parents.items() if parent in frontier and child not in out}
        out |= nxt
        frontier = nxt
    return out


def workers_of(pid: int) -> set[int]:
    """Descendants minus multiprocessing's resource tracker (one per driver, exits with it)."""
    out = set()
    for child in children_of(pid):
        try:
            with open(f"/proc/{child}/cmdline", "rb") as fh:
                if b"resource_tracker" in fh.read():
                    continue
        except OSError:
            continue
        out.add(child)
    return out


def alive(pids: set[int]) -> set[int]:
    out = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat", encoding="utf-8") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] != "Z":
                    out.add(pid)
        except OSError:
            pass
    return out


def wait_gone(pids: set[int], timeout: float = 10.0) -> set[int]:
    deadline = time.monotonic() + timeout
    left = alive(pids)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = alive(left)
    return left


def executions(out_dir: Path) -> dict[str, int]:
    """run id -> how many times the synthetic task really executed it (from its executions.log)."""
    counts = {}
    for log in (out_dir / "artifacts").glob("*/executions.log"):
        counts[log.parent.name] = len(log.read_text(encoding="utf-8").splitlines())
    return counts
