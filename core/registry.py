"""Finds plugins (entry points and explicit registration) and indexes their classes by kind and name.

One :class:`PluginRegistry` per process is built lazily by :func:`default_registry`; nothing is
loaded at import time. A plugin package that fails to import, or whose hook raises, is recorded
in :attr:`PluginRegistry.problems` and skipped: the others still load and list.
"""

from __future__ import annotations

import difflib
import importlib.metadata
from collections.abc import Iterable
from dataclasses import dataclass
from types import ModuleType
from typing import Any, TypeVar

import pluggy
from trenchbot.core import hookspecs
from trenchbot.core.errors import DuplicatePluginError, PluginError, PluginLoadError, UnknownPluginError
from trenchbot.core.kinds import KIND_BASES
from trenchbot.core.plugin import Plugin, PluginKind, validate_plugin_class

ENTRY_POINT_GROUP = "trenchbot"
BUILTIN_DISTRIBUTION = "trenchbot"

P = TypeVar("P", bound=Plugin)


@dataclass(frozen=True, slots=True)
class PluginEntry:
    """One registered plugin class and where it came from."""

    kind: PluginKind
    name: str
    cls: type[Plugin]
    distribution: str
    module: str

    @property
    def summary(self) -> str:
        return self.cls.summary()

    def as_json(self) -> dict[str, str]:
        return {
            "kind": self.kind.value,
            "name": self.name,
            "distribution": self.distribution,
            "module": self.module,
            "summary": self.summary,
        }


@dataclass(frozen=True, slots=True)
class Problem:
    """Something wrong with one plugin package that did not stop the others."""

    distribution: str
    module: str
    message: str


class PluginRegistry:
    """pluggy's manager plus an index of plugin classes.

    ``load_entry_points=False`` gives an empty registry (tests register what they need).
    """

    def __init__(self, *, load_entry_points: bool = True) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self._registration_problems: list[Problem] = []  # entry points that failed to load or register
        self._index_problems: list[Problem] = []  # found while building the index (rebuilt with it)
        self._origin: dict[str, tuple[str, str]] = {}  # pluggy plugin name -> (distribution, module)
        self._index: dict[PluginKind, dict[str, PluginEntry]] | None = None
        self._duplicates: dict[tuple[PluginKind, str], DuplicatePluginError] = {}
        if load_entry_points:
            self.load_entry_points()

    # ------------------------------------------------------------------ registration

    def load_entry_points(self, group: str = ENTRY_POINT_GROUP) -> None:
        for ep in sorted(importlib.metadata.entry_points(group=group), key=_builtin_first):
            dist = ep.dist.name if ep.dist is not None else "?"
            plugin_name = f"{dist}:{ep.name}"
            if self.pm.has_plugin(plugin_name):
                continue
            try:
                obj = ep.load()
            except Exception as exc:  # a broken outside plugin must not break the others
                err = PluginLoadError(dist, ep.value, exc)
                self._registration_problems.append(Problem(dist, ep.value, str(err)))
                continue
            self.register(obj, name=plugin_name, distribution=dist)

    def register(self, obj: ModuleType | object, *, name: str | None = None, distribution: str = "local") -> str:
        """Register a hook-implementing module or object; returns its pluggy name."""
        try:
            plugin_name = self.pm.register(obj, name=name)
        except (ValueError, pluggy.PluginValidationError) as exc:
            module = getattr(obj, "__name__", type(obj).__name__)
            self._registration_problems.append(Problem(distribution, module, f"cannot register: {exc}"))
            return name or module
        assert plugin_name is not None
        module = getattr(obj, "__name__", None) or type(obj).__module__
        self._origin[plugin_name] = (distribution, module)
        self._index = None
        return plugin_name

    def unregister(self, name: str) -> None:
        self.pm.unregister(name=name)
        self._origin.pop(name, None)
        self._index = None

    def register_classes(self, *classes: type[Plugin], name: str | None = None, distribution: str = "local") -> str:
        """Register plugin classes directly (for tests and scripts), as one pseudo package."""
        by_kind: dict[PluginKind, list[type[Plugin]]] = {}
        for cls in classes:
            by_kind.setdefault(cls.kind, []).append(cls)

        class _Classes:
            pass

        holder = _Classes()
        for kind, hook_name in hookspecs.REGISTRATION_HOOKS.items():
            found = by_kind.get(PluginKind(kind), [])
            if found:
                setattr(holder, hook_name, _classes_hook(found))
        label = name or "classes:" + ",".join(c.name for c in classes)
        return self.register(holder, name=label, distribution=distribution)

    # ------------------------------------------------------------------ lookup

    @property
    def problems(self) -> list[Problem]:
        """Everything wrong with some plugin package that did not stop the others."""
        if self._index is None:
            self._build_index()
        return [*self._registration_problems, *self._index_problems]

    @property
    def index(self) -> dict[PluginKind, dict[str, PluginEntry]]:
        if self._index is None:
            self._build_index()
        assert self._index is not None
        return self._index

    def _build_index(self) -> None:
        index: dict[PluginKind, dict[str, PluginEntry]] = {kind: {} for kind in PluginKind}
        self._duplicates = {}
        problems: list[Problem] = []
        for kind_name, hook_name in hookspecs.REGISTRATION_HOOKS.items():
            kind = PluginKind(kind_name)
            caller = getattr(self.pm.hook, hook_name)
            for impl in caller.get_hookimpls():
                dist, module = self._origin.get(impl.plugin_name, ("local", impl.plugin_name))
                try:
                    classes = impl.function() or []
                except Exception as exc:
                    problems.append(Problem(dist, module, f"{hook_name} raised {type(exc).__name__}: {exc}"))
                    continue
                for cls in classes:
                    issues = validate_plugin_class(cls)
                    base = KIND_BASES[kind]
                    if not issues and not issubclass(cls, base):
                        issues.append(f"{cls.__qualname__} is returned by {hook_name} but is not a {base.__name__}")
                    if issues:
                        problems.append(Problem(dist, module, "; ".join(issues)))
                        continue
                    entry = PluginEntry(kind, cls.name, cls, dist, cls.__module__)
                    previous = index[kind].get(cls.name)
                    if previous is not None and previous.cls is not cls:
                        err = DuplicatePluginError(
                            kind.value,
                            cls.name,
                            f"{previous.distribution} ({previous.module})",
                            f"{dist} ({cls.__module__})",
                        )
                        self._duplicates[(kind, cls.name)] = err
                        problems.append(Problem(dist, cls.__module__, str(err)))
                        continue
                    index[kind][cls.name] = entry
        for plugin_name, obj in self.pm.list_name_plugin():
            report = getattr(obj, "load_problems", None)
            if callable(report):
                dist = self._origin.get(plugin_name, ("local", ""))[0]
                for module, message in report():
                    problems.append(Problem(dist, module, message))
        self._index_problems = problems
        self._index = index

    def entries(self, kind: PluginKind | None = None) -> list[PluginEntry]:
        kinds = [kind] if kind is not None else list(PluginKind)
        return [self.index[k][n] for k in kinds for n in sorted(self.index[k])]

    def names(self, kind: PluginKind) -> list[str]:
        return sorted(self.index[kind])

    def get(self, kind: PluginKind, name: str) -> type[Plugin]:
        entries = self.index[kind]
        if (kind, name) in self._duplicates:
            raise self._duplicates[(kind, name)]
        if name not in entries:
            raise UnknownPluginError(unknown_name_message(kind.value, name, entries))
        return entries[name].cls

    def get_typed(self, kind: PluginKind, name: str, base: type[P]) -> type[P]:
        cls = self.get(kind, name)
        if not issubclass(cls, base):
            raise PluginError(f"{kind} plugin {name!r} is not a {base.__name__}")
        return cls

    def create(self, kind: PluginKind, name: str, params: dict[str, Any] | None = None, **kwargs: Any) -> Plugin:
        """Instantiate a plugin by kind and name with validated params."""
        return self.get(kind, name)(params or {}, **kwargs)

    # ------------------------------------------------------------------ events

    @property
    def hook(self) -> Any:
        return self.pm.hook


def unknown_name_message(kind: str, name: str, known: Iterable[str]) -> str:
    choices = sorted(known)
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {kind} plugin {name!r}{hint} (available: {', '.join(choices) or 'none'})"


def _builtin_first(ep: importlib.metadata.EntryPoint) -> tuple[int, str]:
    dist = ep.dist.name if ep.dist is not None else ""
    return (0 if dist == BUILTIN_DISTRIBUTION else 1, f"{dist}:{ep.name}")


def _classes_hook(classes: list[type[Plugin]]) -> Any:
    @hookspecs.hookimpl
    def hook() -> list[type[Plugin]]:
        return list(classes)

    return hook


_DEFAULT: PluginRegistry | None = None


def default_registry() -> PluginRegistry:
    """The process-wide registry, built on first use from the ``trenchbot`` entry points."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = PluginRegistry()
    return _DEFAULT


def set_default_registry(registry: PluginRegistry | None) -> PluginRegistry | None:
    """Swap the process-wide registry (for tests); returns the previous one."""
    global _DEFAULT
    previous, _DEFAULT = _DEFAULT, registry
    return previous
