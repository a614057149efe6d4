"""Reading YAML files with errors that name the file, the line and the column (or the byte)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from trenchbot.core.errors import ConfigError

#: the largest YAML document read (bytes): profiles, worlds and suites are a few kB
MAX_YAML_BYTES = 16 * 1024 * 1024


def read_yaml_document(path: Path) -> Any:
    """The parsed document (None for an empty file); :class:`ConfigError` for unreadable or invalid YAML.

    The file must be UTF-8 (a BOM is allowed): another encoding is an error naming the line and byte
    of the first bad byte. Documents nested too deeply for the parser are an error too.
    """
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(f"{size} bytes is too large for a YAML document (at most {MAX_YAML_BYTES})",
                              source=str(path))
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", source=str(path)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"line {line}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at byte {exc.start} ({exc.reason})",
            source=str(path),
        ) from None
    return parse_yaml_text(text, source=str(path))


def parse_yaml_text(text: str, *, source: str) -> Any:
    """``yaml.safe_load(text)`` with every parser failure as a :class:`ConfigError` naming ``source``."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{where}invalid YAML: {problem}", source=source) from None
    except RecursionError:
        raise ConfigError("invalid YAML: nested too deeply", source=source) from None
