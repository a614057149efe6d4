"""Polling helpers with deadlines, shared by the sensor tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest


def wait_for(predicate: Callable[[], Any], timeout: float = 5.0, step: float = 0.01) -> Any:
    """Poll ``predicate`` until truthy (returned) or fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(step)


def drain(device: Any, until: Callable[[list[Any]], bool], timeout: float = 5.0) -> list[Any]:
    """Read ``device`` (until=+inf) until ``until(messages)`` holds; fail after ``timeout``."""
    out: list[Any] = []
    deadline = time.monotonic() + timeout
    while not until(out):
        if time.monotonic() > deadline:
            pytest.fail(f"{device!r}: got {len(out)} messages in {timeout} s, condition not met")
        out += device.read(float("inf"))
        time.sleep(0.01)
    return out
