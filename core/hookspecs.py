"""Every trenchbot hook. These docstrings are the reference for plugin authors.

A plugin package is a module (or object) with functions marked ``@hookimpl`` named after the
specs below. Built-in plugins are registered exactly like outside ones: through the ``trenchbot``
entry-point group in their distribution's metadata::

    [project.entry-points.trenchbot]
    my_planner = "my_package.plugin"

Registration hooks return lists of plugin **classes** (not instances); the runtime instantiates
them per profile. Each class needs ``name`` (unique within its kind, lower-case, hyphenated), a
pydantic ``Config`` and the base of its kind from :mod:`trenchbot.core.kinds`.

Hooks are for discovery and run events; the per-tick data path calls plugin instances directly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    import typer
    from trenchbot.core.kinds import RunInfo
    from trenchbot.core.plugin import Plugin

PROJECT = "trenchbot"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def trenchbot_register_devices() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Device classes (:class:`~trenchbot.core.kinds.Device`): hardware drivers, simulator fakes,
    log replay. A profile's ``devices:`` section picks them by ``type``."""


@hookspec
def trenchbot_register_perception() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Perception classes (:class:`~trenchbot.core.kinds.Perception`): depth -> pseudo-laser,
    scan fusion, attitude filters, de-skew."""


@hookspec
def trenchbot_register_slam() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """SLAM classes (:class:`~trenchbot.core.kinds.Slam`)."""


@hookspec
def trenchbot_register_planners() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Global planner classes (:class:`~trenchbot.core.kinds.Planner`)."""


@hookspec
def trenchbot_register_controllers() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Controller classes (:class:`~trenchbot.core.kinds.Controller`): local planners and trackers."""


@hookspec
def trenchbot_register_fusion_policies() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Global/local fusion policy classes (:class:`~trenchbot.core.kinds.FusionPolicy`)."""


@hookspec
def trenchbot_register_observers() -> list[type[Plugin]]:  # type: ignore[empty-body]
    """Observer classes (:class:`~trenchbot.core.kinds.Observer`): recorders, monitors, metrics."""


@hookspec
def trenchbot_register_commands(app: typer.Typer) -> None:
    """Add sub-commands to the ``trenchbot`` CLI (``app.command()`` or ``app.add_typer()``).

    Called once when the CLI starts. A command name that already exists is an error.
    """


@hookspec
def trenchbot_run_start(info: RunInfo) -> None:
    """A run has started: every plugin instance is active."""


@hookspec
def trenchbot_run_end(info: RunInfo, summary: dict[str, Any]) -> None:
    """A run has ended (normally or not); ``summary['status']`` says how."""


REGISTRATION_HOOKS: dict[str, str] = {
    "device": "trenchbot_register_devices",
    "perception": "trenchbot_register_perception",
    "slam": "trenchbot_register_slam",
    "planner": "trenchbot_register_planners",
    "controller": "trenchbot_register_controllers",
    "fusion": "trenchbot_register_fusion_policies",
    "observer": "trenchbot_register_observers",
}
