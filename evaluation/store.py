"""The result folder of one sweep: manifest, per-run results and error records, artifacts.

Layout under the sweep's output folder::

    sweep.json                      manifest: the spec, every planned run (id, point, seed)
    sessions.jsonl                  one line per invocation: engine, workers, counts, wall time
    results/ab/<run_id>.json        the result: identity summary + metrics (deterministic content)
    results/ab/<run_id>.meta.json   provenance: wall time, host, pid, engine, git commit, finished at
    results/ab/<run_id>.error.json  the last failure of a run without a result (retried next time)
    artifacts/<run_id>/             recordings a task writes (maps, trajectories, .rrd)

Only the driver writes here, always atomically (temp file in the same folder, fsync, rename), so a
crash at any moment leaves either the old file or the new one, never a torn one. A run is done
exactly when its result file exists.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from trenchbot.core import fileio, jsonout
from trenchbot.core.errors import ConfigError

MANIFEST = "sweep.json"
SESSIONS = "sessions.jsonl"


def atomic_write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` atomically (:func:`trenchbot.core.fileio.atomic_write_text`)."""
    fileio.atomic_write_text(path, text)


def dump_json(data: Any) -> str:
    return jsonout.dumps(data, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


class ResultStore:
    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    # ------------------------------------------------------------------ paths

    def _stem(self, run_id: str) -> Path:
        return self.root / "results" / run_id[:2] / run_id

    def result_path(self, run_id: str) -> Path:
        return self._stem(run_id).with_suffix(".json")

    def meta_path(self, run_id: str) -> Path:
        return self._stem(run_id).with_suffix(".meta.json")

    def error_path(self, run_id: str) -> Path:
        return self._stem(run_id).with_suffix(".error.json")

    def artifact_dir(self, run_id: str) -> Path:
        return self.root / "artifacts" / run_id

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    # ------------------------------------------------------------------ state

    def has_result(self, run_id: str) -> bool:
        return self.result_path(run_id).is_file()

    def has_error(self, run_id: str) -> bool:
        return self.error_path(run_id).is_file()

    def read_result(self, run_id: str) -> dict[str, Any] | None:
        return self._read(self.result_path(run_id))

    def read_error(self, run_id: str) -> dict[str, Any] | None:
        return self._read(self.error_path(run_id))

    def read_meta(self, run_id: str) -> dict[str, Any] | None:
        return self._read(self.meta_path(run_id))

    def _read(self, path: Path) -> dict[str, Any] | None:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"corrupt JSON at line {exc.lineno}: {exc.msg}", source=str(path)) from None
        if not isinstance(data, dict):
            raise ConfigError("expected a JSON object", source=str(path))
        return data

    # ------------------------------------------------------------------ writes

    def write_result(self, run_id: str, result: dict[str, Any], meta: dict[str, Any]) -> None:
        atomic_write_text(self.meta_path(run_id), dump_json(meta))
        atomic_write_text(self.result_path(run_id), dump_json(result))
        with contextlib.suppress(FileNotFoundError):
            self.error_path(run_id).unlink()

    def write_error(self, run_id: str, record: dict[str, Any]) -> None:
        atomic_write_text(self.error_path(run_id), dump_json(record))

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        atomic_write_text(self.manifest_path, dump_json(manifest))

    def read_manifest(self) -> dict[str, Any]:
        data = self._read(self.manifest_path)
        if data is None:
            raise ConfigError(f"no {MANIFEST} here: not a sweep output folder", source=str(self.root))
        return data

    def append_session(self, record: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        line = jsonout.dumps(record, sort_keys=True) + "\n"
        with open(self.root / SESSIONS, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def sessions(self) -> Iterator[dict[str, Any]]:
        path = self.root / SESSIONS
        if not path.is_file():
            return
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                continue  # a line torn by a kill -9 is skipped, never fatal
