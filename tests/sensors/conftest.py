"""Fixtures for the driver/fake tests: wall-clock contexts, fakes on ptys that are always torn down.

Every blocking step in these tests has a deadline; pytest-timeout (when installed) adds a per-test
guard on top through the ``timeout`` marker, which is registered here so the suite also runs
without the plugin.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from trenchbot.core.clock import WallClock
from trenchbot.core.context import RuntimeContext


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "timeout(seconds): per-test time limit (pytest-timeout)")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if "tests/sensors" in str(item.fspath).replace("\\", "/") and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(30))


@pytest.fixture
def wall_context() -> RuntimeContext:
    return RuntimeContext(clock=WallClock())


@pytest.fixture
def fakes() -> Iterator[list[Any]]:
    """Append started fakes here; they are stopped after the test whatever happens."""
    started: list[Any] = []
    yield started
    for fake in started:
        fake.stop()


@pytest.fixture
def plugins_to_close() -> Iterator[list[Any]]:
    opened: list[Any] = []
    yield opened
    for plugin in opened:
        plugin.close()
