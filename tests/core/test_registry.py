"""Plugin discovery: entry points, duplicates, broken outside packages, did-you-mean."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from typing import ClassVar

import pytest
from trenchbot.core.errors import DuplicatePluginError, UnknownPluginError
from trenchbot.core.hookspecs import hookimpl
from trenchbot.core.kinds import Planner, PlanResult
from trenchbot.core.plugin import PluginKind
from trenchbot.core.registry import PluginRegistry


class PlannerA(Planner):
    """A test planner."""

    name: ClassVar[str] = "same-name"

    def plan(self, grid, start, goal):
        return PlanResult(False, reason="test")


class PlannerB(PlannerA):
    """Another test planner with the same name."""


def test_builtins_register_through_entry_points():
    registry = PluginRegistry()
    dists = {e.distribution for e in registry.entries()}
    assert "trenchbot" in dists
    assert registry.get(PluginKind.SLAM, "dead-reckoning").__module__ == "trenchbot.plugins.slam.dead_reckoning"
    eps = {ep.value for ep in importlib.metadata.entry_points(group="trenchbot") if ep.dist.name == "trenchbot"}
    assert "trenchbot.plugins.planners:hooks" in eps


def test_unknown_name_suggests_the_closest():
    registry = PluginRegistry()
    with pytest.raises(UnknownPluginError, match="did you mean 'dead-reckoning'"):
        registry.get(PluginKind.SLAM, "dead-reckonning")


def test_duplicate_names_are_reported_with_both_origins():
    registry = PluginRegistry(load_entry_points=False)
    registry.register_classes(PlannerA, name="one", distribution="dist-one")
    registry.register_classes(PlannerB, name="two", distribution="dist-two")
    with pytest.raises(DuplicatePluginError) as info:
        registry.get(PluginKind.PLANNER, "same-name")
    assert "dist-one" in str(info.value) and "dist-two" in str(info.value)
    assert any("same-name" in p.message for p in registry.problems)


def test_broken_hook_does_not_hide_the_others():
    class Broken:
        @hookimpl
        def trenchbot_register_planners(self):
            raise ImportError("missing dependency libfoo")

    registry = PluginRegistry()
    registry.register(Broken(), name="broken", distribution="broken-dist")
    assert "dead-reckoning" in registry.names(PluginKind.SLAM)
    problem = next(p for p in registry.problems if p.distribution == "broken-dist")
    assert "libfoo" in problem.message


def test_invalid_plugin_classes_are_rejected_with_a_reason():
    class NoName(Planner):
        """Has a bad name."""

        name: ClassVar[str] = "Bad_Name"

        def plan(self, grid, start, goal):
            return PlanResult(False)

    class Abstract(Planner):
        """Forgot plan()."""

        name: ClassVar[str] = "abstract-one"

    registry = PluginRegistry(load_entry_points=False)
    registry.register_classes(NoName, Abstract, name="bad")
    assert registry.names(PluginKind.PLANNER) == []
    text = " ".join(p.message for p in registry.problems)
    assert "lower-case and hyphenated" in text and "abstract" in text


def test_plugin_returned_by_the_wrong_hook_is_rejected():
    class Wrong:
        @hookimpl
        def trenchbot_register_slam(self):
            return [PlannerA]

    registry = PluginRegistry(load_entry_points=False)
    registry.register(Wrong(), name="wrong")
    assert registry.names(PluginKind.SLAM) == []
    assert "not a Slam" in registry.problems[0].message


def test_plugins_json_lists_builtins_and_the_example_outside_plugin():
    try:
        importlib.metadata.distribution("trenchbot-example-plugin")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example plugin not installed: pip install -e tests/example_plugin")
    out = subprocess.run(
        [sys.executable, "-m", "trenchbot.core.cli", "plugins", "--json"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert all(set(r) == {"kind", "name", "distribution", "module", "summary"} for r in rows)
    by_name = {(r["kind"], r["name"]): r for r in rows}
    assert by_name[("slam", "dead-reckoning")]["distribution"] == "trenchbot"
    example = by_name[("planner", "greedy-best-first")]
    assert example["distribution"] == "trenchbot-example-plugin"
    assert example["module"] == "trenchbot_example"
    assert example["summary"].startswith("Greedy best-first")
