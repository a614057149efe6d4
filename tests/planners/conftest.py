"""Fixtures for the planner tests: the MovingAI data folder and small hand-made grids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def movingai(shared_data: Path) -> Path:
    folder = shared_data / "movingai"
    if not (folder / "maps").is_dir() or not (folder / "scen").is_dir():
        pytest.skip(f"MovingAI data absent under {folder}")
    return folder


def grid_from(text: str) -> np.ndarray:
    """A boolean obstacle grid from rows of '.' (free) and '#' (obstacle), first row = row 0."""
    rows = [line.strip() for line in text.strip().splitlines()]
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
