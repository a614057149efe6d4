"""Helpers for the planner tests (a uniquely named module, not conftest: test folders share sys.path)."""

from __future__ import annotations

import numpy as np


def grid_from(text: str) -> np.ndarray:
    """A boolean obstacle grid from rows of '.' (free) and '#' (obstacle), first row = row 0."""
    rows = [line.strip() for line in text.strip().splitlines()]
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
