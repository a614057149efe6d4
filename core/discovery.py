"""How trenchbot's own plugin packages register: by walking their modules.

A built-in package (``trenchbot.plugins.planners``, ``trenchbot.sim``...) exposes
``hooks = BuiltinPackage(__name__)`` and its entry point names that object. Every module below
the package may define:

- ``PLUGINS = [ClassA, ClassB]``: plugin classes, sorted into the registration hooks by kind;
- ``register_commands(app)``: CLI sub-commands (the ``trenchbot_register_commands`` hook).

So adding a built-in plugin means adding a module, never editing a central list. Outside
packages may use the same helper or write the hooks by hand (see docs/writing-plugins.md).
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from trenchbot.core.hookspecs import hookimpl
from trenchbot.core.kinds import KIND_BASES
from trenchbot.core.plugin import Plugin, PluginKind

if TYPE_CHECKING:
    import typer


class BuiltinPackage:
    """Hook implementations for every module below one package."""

    def __init__(self, package: str) -> None:
        self.package = package
        self._modules: list[ModuleType] | None = None
        self.problems: list[tuple[str, str]] = []  # (module, message) of modules that failed to import

    def module_names(self) -> list[str]:
        root = importlib.import_module(self.package)
        names = [self.package]
        paths = getattr(root, "__path__", None)
        if paths is not None:
            names += sorted(info.name for info in pkgutil.walk_packages(paths, self.package + "."))
        return names

    def modules(self) -> list[ModuleType]:
        if self._modules is None:
            self._modules = [m for m in (self._import(name) for name in self.module_names()) if m is not None]
        return self._modules

    def _import(self, name: str) -> ModuleType | None:
        try:
            return importlib.import_module(name)
        except Exception as exc:  # one broken module must not hide its siblings
            problem = (name, f"failed to import: {type(exc).__name__}: {exc}")
            if problem not in self.problems:
                self.problems.append(problem)
            return None

    def command_modules(self) -> list[ModuleType]:
        """Only the modules that define ``register_commands``, found without importing the others.

        Keeps ``trenchbot --help`` from importing every algorithm and its dependencies.
        """
        found = []
        for name in self.module_names():
            spec = importlib.util.find_spec(name)
            origin = spec.origin if spec is not None else None
            try:
                source = Path(origin).read_text(encoding="utf-8") if origin and origin.endswith(".py") else ""
            except OSError:
                source = ""
            if "def register_commands(" in source:
                module = self._import(name)
                if module is not None:
                    found.append(module)
        return found

    def load_problems(self) -> list[tuple[str, str]]:
        self.modules()
        return list(self.problems)

    def classes(self, kind: PluginKind) -> list[type[Plugin]]:
        base = KIND_BASES[kind]
        out: list[type[Plugin]] = []
        for module in self.modules():
            for cls in getattr(module, "PLUGINS", ()):
                if isinstance(cls, type) and issubclass(cls, base) and cls not in out:
                    out.append(cls)
        return out

    @hookimpl
    def trenchbot_register_devices(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.DEVICE)

    @hookimpl
    def trenchbot_register_perception(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.PERCEPTION)

    @hookimpl
    def trenchbot_register_slam(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.SLAM)

    @hookimpl
    def trenchbot_register_planners(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.PLANNER)

    @hookimpl
    def trenchbot_register_controllers(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.CONTROLLER)

    @hookimpl
    def trenchbot_register_fusion_policies(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.FUSION)

    @hookimpl
    def trenchbot_register_observers(self) -> list[type[Plugin]]:
        return self.classes(PluginKind.OBSERVER)

    @hookimpl
    def trenchbot_register_commands(self, app: typer.Typer) -> None:
        for module in self.command_modules():
            register: Any = getattr(module, "register_commands", None)
            if callable(register):
                register(app)

    def __repr__(self) -> str:
        return f"<BuiltinPackage {self.package}>"
