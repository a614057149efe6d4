"""Fixtures for the inspection tests; the helpers live in inspection_support.py."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from inspection_support import run_inspection
from trenchbot.core.runtime import Runtime


@pytest.fixture(scope="session")
def run_mission() -> Callable[..., Runtime]:
    return run_inspection
