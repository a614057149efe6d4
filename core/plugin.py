"""The plugin base class and its lifecycle.

Every plugin class has a unique ``name`` within its ``kind``, a pydantic ``Config`` that holds its
parameters, and the lifecycle (Nav2's managed nodes, reduced to what a Python process needs)::

    created --configure()--> configured --activate()--> active
    active --deactivate()--> configured --close()--> closed

Subclasses override the ``on_configure`` / ``on_activate`` / ``on_deactivate`` / ``on_close``
hooks; the public methods enforce the order, so a plugin never sees ``activate`` before
``configure``. ``close`` is always safe to call, from any state, more than once.
"""

from __future__ import annotations

import enum
import inspect
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError
from trenchbot.core.errors import ConfigError, LifecycleError

if TYPE_CHECKING:
    from trenchbot.core.context import RuntimeContext
    from trenchbot.core.messages import Message

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")


class PluginKind(enum.StrEnum):
    """The kinds of plugin, each with its own registration hook and interface (``core.kinds``)."""

    DEVICE = "device"
    PERCEPTION = "perception"
    SLAM = "slam"
    PLANNER = "planner"
    CONTROLLER = "controller"
    FUSION = "fusion"
    OBSERVER = "observer"

    def __str__(self) -> str:
        return self.value


class LifecycleState(enum.StrEnum):
    CREATED = "created"
    CONFIGURED = "configured"
    ACTIVE = "active"
    CLOSED = "closed"


class PluginConfig(BaseModel):
    """Base of every plugin's ``Config``: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


class Plugin:
    """Base of all plugins. See the module docstring for the lifecycle."""

    name: ClassVar[str]
    kind: ClassVar[PluginKind]
    Config: ClassVar[type[PluginConfig]] = PluginConfig

    def __init__(
        self,
        config: PluginConfig | Mapping[str, Any] | None = None,
        *,
        context: RuntimeContext | None = None,
        instance_id: str | None = None,
    ) -> None:
        self.instance_id = instance_id or self.name
        self.config = self.parse_config(config, where=self.instance_id)
        self._context = context
        self.state = LifecycleState.CREATED

    # ------------------------------------------------------------------ class helpers

    @classmethod
    def summary(cls) -> str:
        """First line of the class docstring: what ``trenchbot plugins`` shows."""
        doc = inspect.getdoc(cls) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""

    @classmethod
    def parse_config(cls, config: PluginConfig | Mapping[str, Any] | None, *, where: str = "") -> PluginConfig:
        """Validate parameters into ``cls.Config``; a :class:`ConfigError` names the bad key and type."""
        if isinstance(config, cls.Config):
            return config
        if isinstance(config, PluginConfig):
            config = config.model_dump()
        try:
            return cls.Config.model_validate(dict(config or {}))
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, prefix="params"), source=where) from None

    @property
    def context(self) -> RuntimeContext:
        if self._context is None:
            from trenchbot.core.context import RuntimeContext

            self._context = RuntimeContext()
        return self._context

    def publish(self, message: Message) -> None:
        """Send a diagnostic message to the run's observers (recorders, operator view)."""
        self.context.publish(self.instance_id, message)

    # ------------------------------------------------------------------ lifecycle

    def configure(self) -> None:
        self._require(LifecycleState.CREATED, "configure")
        self.on_configure()
        self.state = LifecycleState.CONFIGURED

    def activate(self) -> None:
        self._require(LifecycleState.CONFIGURED, "activate")
        self.on_activate()
        self.state = LifecycleState.ACTIVE

    def deactivate(self) -> None:
        self._require(LifecycleState.ACTIVE, "deactivate")
        try:
            self.on_deactivate()
        finally:
            self.state = LifecycleState.CONFIGURED

    def close(self) -> None:
        if self.state is LifecycleState.CLOSED:
            return
        try:
            if self.state is LifecycleState.ACTIVE:
                self.deactivate()
        finally:
            try:
                self.on_close()
            finally:
                self.state = LifecycleState.CLOSED

    def setup(self) -> None:
        """configure + activate, for library use and tests."""
        self.configure()
        self.activate()

    def _require(self, state: LifecycleState, action: str) -> None:
        if self.state is not state:
            raise LifecycleError(
                f"{self.kind} plugin {self.instance_id!r} ({self.name}): cannot {action} "
                f"in state {self.state.value!r} (needs {state.value!r})"
            )

    # hooks for subclasses --------------------------------------------------------

    def on_configure(self) -> None:
        """Allocate resources, open files/ports (but do not start streaming)."""

    def on_activate(self) -> None:
        """Start work: motors, streams, threads."""

    def on_deactivate(self) -> None:
        """Stop work; must leave actuators stopped."""

    def on_close(self) -> None:
        """Release everything; called even after a failed configure."""

    def report(self) -> dict[str, Any]:
        """Figures this instance adds to the run's ``summary.json`` (merged at the top level).

        Called once at the end of a run, before shut-down, on every instance that is still
        active: a fusion policy reports ``success`` and ``path_length_m``, the simulator
        ``collisions``, a SLAM plugin its keyframe counts, and so on.
        """
        return {}

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.kind}:{self.name} id={self.instance_id!r} {self.state.value}>"


def format_validation_error(exc: ValidationError, prefix: str = "") -> str:
    """One line per pydantic error: ``key.path: message (got VALUE)``."""
    lines = []
    for err in exc.errors():
        path = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        got = err.get("input")
        got_text = "" if err["type"] in ("missing",) or isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"{path}: {msg}{got_text}")
    return "; ".join(lines)


def validate_plugin_class(cls: object) -> list[str]:
    """Problems with a plugin class (empty list when it is well formed)."""
    problems: list[str] = []
    if not (isinstance(cls, type) and issubclass(cls, Plugin)):
        return [f"{cls!r} is not a subclass of trenchbot.core.plugin.Plugin"]
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        problems.append(f"{cls.__qualname__}.name must be short, lower-case and hyphenated, got {name!r}")
    if not isinstance(getattr(cls, "kind", None), PluginKind):
        problems.append(f"{cls.__qualname__}.kind must be a PluginKind")
    if not (isinstance(cls.Config, type) and issubclass(cls.Config, BaseModel)):
        problems.append(f"{cls.__qualname__}.Config must be a pydantic model")
    if inspect.isabstract(cls):
        missing = sorted(getattr(cls, "__abstractmethods__", ()))
        problems.append(f"{cls.__qualname__} is abstract: it does not implement {missing}")
    return problems
