"""Comparative evaluation: sweep specifications, resumable runners on process pools / Ray / Dask, reports.

Each module may list plugin classes in ``PLUGINS`` and add CLI commands with ``register_commands``.
"""

from trenchbot.core.discovery import BuiltinPackage

hooks = BuiltinPackage(__name__)
