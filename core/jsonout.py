"""Strict JSON for every file and line trenchbot writes.

Python's :mod:`json` writes ``NaN``, ``Infinity`` and ``-Infinity`` by default, which are not JSON
(RFC 8259): jq, Node's ``JSON.parse`` and most other parsers reject them. :func:`dumps` maps every
non-finite float to ``null`` (the documented sentinel for "no value": an unreachable clearance,
a ratio over nothing), turns numpy scalars and arrays into Python values, and then serialises
with ``allow_nan=False`` so that nothing non-standard can slip through.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(value: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """``value`` with NaN/inf floats as None, numpy values as Python ones, tuples as lists.

    Objects :mod:`json` cannot write go through ``default`` (its result is cleaned in turn), or
    are left as they are (and :func:`json.dumps` raises ``TypeError`` on them) when it is None.
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Mapping):
        return {k if isinstance(k, str) else str(k): jsonable(v, default) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v, default) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), default)
    if isinstance(value, Enum):
        return jsonable(value.value, default)
    if isinstance(value, Path):
        return str(value)
    if default is not None:
        return jsonable(default(value), None)
    return value


def dumps(value: Any, *, default: Callable[[Any], Any] | None = None, **kwargs: Any) -> str:
    """:func:`json.dumps` of :func:`jsonable` ``(value)`` with ``allow_nan=False`` (strict JSON)."""
    kwargs.pop("allow_nan", None)
    return json.dumps(jsonable(value, default), allow_nan=False, **kwargs)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


def loads_strict(text: str) -> Any:
    """Parse JSON as strict parsers do: ``NaN``, ``Infinity`` and ``-Infinity`` raise ``ValueError``."""
    return json.loads(text, parse_constant=_refuse_constant)
