"""The trench simulator: world model, robot motion, ray casting, and the fake devices that read it.

No algorithm imports this package: algorithms see the world only through device messages.
"""

from trenchbot.core.discovery import BuiltinPackage

hooks = BuiltinPackage(__name__)
