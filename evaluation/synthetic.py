"""A cheap, deterministic task for testing the harness itself (and for trying an engine).

``run_synthetic`` draws its metrics from a generator seeded by (seed, method, difficulty), so the
same run always returns the same numbers, on any engine, in any order. Parameters:

- ``method`` (str), ``difficulty`` (float): change the metrics like a real method / world would;
- ``sleep_s`` (float): wall time to spend, to make interrupting a sweep half-way possible;
- ``fail_seeds`` (list of int): raise :class:`SyntheticFailure` for these seeds;
- ``crash_seeds`` (list of int): kill the worker process (``os._exit``) for these seeds;
- ``fail_unless`` (path): raise unless this file exists (a failure that a later retry fixes);
- ``record`` (bool, default true): append one line per execution to ``artifact_dir/executions.log``,
  which is how the tests count how often each run really executed.
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import TrenchbotError

BASE_TIME = {"baseline": 10.0, "proposed": 8.0}


class SyntheticFailure(TrenchbotError):
    """The synthetic task was told to fail."""


def _stable_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def run_synthetic(params: dict[str, Any]) -> dict[str, Any]:
    seed = int(params["seed"])
    method = str(params.get("method", "baseline"))
    difficulty = float(params.get("difficulty", 1.0))
    if params.get("record", True):
        folder = Path(params["artifact_dir"])
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / "executions.log", "a", encoding="utf-8") as fh:
            fh.write(f"{os.getpid()} {time.time():.6f}\n")
    sleep_s = float(params.get("sleep_s", 0.0))
    if sleep_s > 0:
        time.sleep(sleep_s)
    if seed in params.get("crash_seeds", []):
        os._exit(3)
    if seed in params.get("fail_seeds", []):
        raise SyntheticFailure(f"told to fail for seed {seed}")
    gate = params.get("fail_unless")
    if gate and not Path(gate).exists():
        raise SyntheticFailure(f"{gate} does not exist yet")
    rng = np.random.default_rng([seed, _stable_int(method), _stable_int(repr(difficulty))])
    time_s = BASE_TIME.get(method, 9.0) * difficulty * (1.0 + 0.1 * rng.standard_normal())
    length_m = 10.0 * difficulty * (1.0 + 0.05 * abs(rng.standard_normal()))
    return {
        "time_s": round(float(time_s), 9),
        "length_m": round(float(length_m), 9),
        "success": bool(rng.random() > 0.1),
        "turns": int(rng.integers(0, 10)),
    }
