"""Fixtures for the planner tests: the MovingAI data folder and small hand-made grids."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def movingai(shared_data: Path) -> Path:
    folder = shared_data / "movingai"
    if not (folder / "maps").is_dir() or not (folder / "scen").is_dir():
        pytest.skip(f"MovingAI data absent under {folder}")
    return folder
