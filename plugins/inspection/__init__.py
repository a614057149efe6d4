"""Built-in inspection plugins: payload monitoring, alarms, condition assessment, reports.

Each module lists its classes in ``PLUGINS`` (see trenchbot.core.discovery).
"""

from trenchbot.core.discovery import BuiltinPackage

hooks = BuiltinPackage(__name__)
