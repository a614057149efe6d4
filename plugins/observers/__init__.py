"""Built-in observers: recorders and metrics that see every message of a run.

Each module lists its classes in ``PLUGINS`` (see trenchbot.core.discovery).
"""

from trenchbot.core.discovery import BuiltinPackage

hooks = BuiltinPackage(__name__)
