"""The trenchbot runtime: messages, plugin kinds and hooks, profiles, clocks, runtime, CLI.

``core`` imports no plugin: plugins depend on core, never the reverse.
"""
