"""Task functions that run one experiment of another area's code inside the sweep harness.

Each is ``task(params: dict) -> dict[str, number]`` (see ``trenchbot.evaluation.worker``). They
import the area's code lazily, so that planning a sweep never needs it and a missing area fails as
that run's error record, not as an import error of the harness.
"""
