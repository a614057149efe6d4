"""Reading YAML files with errors that name the file, the line and the column."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from trenchbot.core.errors import ConfigError


def read_yaml_document(path: Path) -> Any:
    """The parsed document (None for an empty file); :class:`ConfigError` for unreadable or invalid YAML."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", source=str(path)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{where}invalid YAML: {problem}", source=str(path)) from None
