"""Fixtures for the evaluation harness tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from eval_helpers import synthetic_spec


@pytest.fixture
def write_spec(tmp_path: Path) -> Callable[..., Path]:
    def write(data: dict[str, Any] | None = None, name: str = "spec.yaml", **changes: Any) -> Path:
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data if data is not None else synthetic_spec(**changes)), encoding="utf-8")
        return path

    return write
