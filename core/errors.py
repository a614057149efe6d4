"""Typed errors, one family per plugin kind, so that callers and evaluation can count them.

Every error trenchbot raises on purpose derives from :class:`TrenchbotError`. The CLI turns
them into a one-line message and an exit status (``exit_code``) instead of a traceback.
"""

from __future__ import annotations


class TrenchbotError(Exception):
    """Base of every error trenchbot raises on purpose."""

    exit_code: int = 1


# --------------------------------------------------------------------------- configuration


class ConfigError(TrenchbotError):
    """A profile, world, sweep or parameter file is invalid. Exit status 2."""

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None, key_path: str | None = None) -> None:
        self.source = source
        self.key_path = key_path
        where = ": ".join(part for part in (source, key_path) if part)
        super().__init__(f"{where}: {message}" if where else message)


# --------------------------------------------------------------------------- plugins


class PluginError(TrenchbotError):
    """A plugin could not be loaded, registered, built or driven through its lifecycle."""


class PluginLoadError(PluginError):
    """An outside plugin failed to import; names the distribution and module."""

    def __init__(self, distribution: str, module: str, cause: BaseException) -> None:
        self.distribution = distribution
        self.module = module
        self.cause = cause
        super().__init__(
            f"plugin package {distribution!r} (module {module!r}) failed to load: "
            f"{type(cause).__name__}: {cause}"
        )


class DuplicatePluginError(PluginError):
    def __init__(self, kind: str, name: str, first: str, second: str) -> None:
        self.kind, self.name = kind, name
        super().__init__(f"two {kind} plugins are named {name!r}: one from {first}, one from {second}")


class UnknownPluginError(PluginError):
    pass


class LifecycleError(PluginError):
    """A plugin method was called in the wrong lifecycle state, or a lifecycle step failed."""


# --------------------------------------------------------------------------- devices


class DeviceError(TrenchbotError):
    """A device failed: cannot be opened, timed out, spoke garbage, went away."""


class DeviceNotFound(DeviceError):
    pass


class DeviceTimeout(DeviceError):
    pass


class ProtocolError(DeviceError):
    """Bytes from a device did not parse (bad sync, checksum, length)."""


class DeviceDisconnected(DeviceError):
    pass


# --------------------------------------------------------------------------- perception / slam


class PerceptionError(TrenchbotError):
    pass


class SlamError(TrenchbotError):
    pass


class LogFormatError(TrenchbotError):
    """A recorded log (CARMEN, bag) is malformed; names the file and line or topic."""

    exit_code = 2


# --------------------------------------------------------------------------- planning


class PlanningError(TrenchbotError):
    pass


class StartOccupied(PlanningError):
    pass


class GoalOccupied(PlanningError):
    pass


class OutOfBounds(PlanningError):
    pass


class NoPathFound(PlanningError):
    pass


# --------------------------------------------------------------------------- control


class ControllerError(TrenchbotError):
    pass


class NoValidTrajectory(ControllerError):
    pass
