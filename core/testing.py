"""pytest plugin for trenchbot and for plugin authors (registered through the ``pytest11`` entry point).

Fixtures:

- ``trenchbot_registry``: a fresh registry with every installed plugin (entry points), installed
  as the process default for the test and restored afterwards.
- ``empty_registry``: a registry with no plugins at all, also installed as the default.
- ``register_plugin``: ``register_plugin(MyPlanner, ...)`` registers classes for one test only.
- ``runtime_context``: a :class:`RuntimeContext` on a simulated clock with seed 0.
- ``make_runtime``: ``make_runtime(profile_dict_or_name, overrides=[...])`` builds a
  :class:`Runtime` on the current default registry; every runtime it made is shut down at teardown.
- ``recording_chassis``: a fake actuator that records every command and stop (gpiozero-style mock).

Example, in a plugin package's tests::

    def test_my_planner_plans(register_plugin, make_runtime):
        register_plugin(MyPlanner)
        rt = make_runtime({"name": "t", "planner": {"type": "my-planner"}})
        ...
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import pytest
from trenchbot.core.context import RuntimeContext
from trenchbot.core.kinds import Actuator
from trenchbot.core.messages import Message, TrackCommand
from trenchbot.core.plugin import Plugin
from trenchbot.core.profile import Profile, load_profile, validate_profile
from trenchbot.core.registry import PluginRegistry, set_default_registry
from trenchbot.core.runtime import Runtime


class RecordingChassis(Actuator):
    """A chassis that moves nothing and remembers everything it was told."""

    name: ClassVar[str] = "recording-chassis"

    def on_configure(self) -> None:
        self.commands: list[TrackCommand] = []
        self.stops = 0
        self.events: list[str] = []

    def send(self, command: TrackCommand) -> None:
        self.commands.append(command)
        self.events.append("send")

    def stop(self) -> None:
        self.stops += 1
        self.events.append("stop")

    def read(self, until: float) -> Sequence[Message]:
        return []


@pytest.fixture
def trenchbot_registry() -> Iterator[PluginRegistry]:
    registry = PluginRegistry()
    previous = set_default_registry(registry)
    try:
        yield registry
    finally:
        set_default_registry(previous)


@pytest.fixture
def empty_registry() -> Iterator[PluginRegistry]:
    registry = PluginRegistry(load_entry_points=False)
    previous = set_default_registry(registry)
    try:
        yield registry
    finally:
        set_default_registry(previous)


@pytest.fixture
def register_plugin(trenchbot_registry: PluginRegistry) -> Iterator[Callable[..., str]]:
    names: list[str] = []

    def register(*classes: type[Plugin], distribution: str = "test") -> str:
        name = trenchbot_registry.register_classes(
            *classes, name=f"test:{len(names)}:" + ",".join(c.name for c in classes), distribution=distribution
        )
        names.append(name)
        return name

    yield register
    for name in names:
        if trenchbot_registry.pm.has_plugin(name):
            trenchbot_registry.unregister(name)


@pytest.fixture
def runtime_context() -> RuntimeContext:
    return RuntimeContext(seed=0)


@pytest.fixture
def make_runtime(tmp_path: Path) -> Iterator[Callable[..., Runtime]]:
    from trenchbot.core.registry import default_registry

    made: list[Runtime] = []

    def make(
        profile: str | Mapping[str, Any] | Profile,
        overrides: Sequence[str] = (),
        *,
        output_dir: Path | None = None,
    ) -> Runtime:
        registry = default_registry()
        if isinstance(profile, Profile):
            resolved = profile
        elif isinstance(profile, Mapping):
            resolved = validate_profile(dict(profile), source="<test profile>", registry=registry)
        else:
            resolved = load_profile(profile, overrides, registry=registry)
        runtime = Runtime(resolved, registry=registry, output_dir=output_dir or tmp_path / "run")
        made.append(runtime)
        return runtime

    yield make
    for runtime in made:
        runtime.shut_down()


@pytest.fixture
def recording_chassis(register_plugin: Callable[..., str]) -> type[RecordingChassis]:
    register_plugin(RecordingChassis)
    return RecordingChassis
