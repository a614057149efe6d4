"""What a running plugin may ask of the runtime: the clock, seeded randomness, geometry, peers."""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from trenchbot.core.clock import Clock, SimulatedClock

if TYPE_CHECKING:
    from trenchbot.core.messages import Message
    from trenchbot.core.plugin import Plugin
    from trenchbot.core.profile import RobotSpec

P = TypeVar("P", bound="Plugin")


class RuntimeContext:
    """Shared by every plugin instance of one run.

    - ``clock``: the run's clock (simulated on the bench, wall on the robot, log time on replay).
    - ``rng(key)``: a numpy Generator seeded from the run seed and ``key`` (use the instance id),
      so adding a plugin never changes another plugin's random stream.
    - ``robot``: the profile's robot geometry and sensor extrinsics.
    - ``instance(id, cls)``: another plugin instance of the same run (a fake sensor asks for the
      simulator this way).
    - ``output_dir``: where this run writes its files, or None.
    """

    def __init__(
        self,
        *,
        clock: Clock | None = None,
        seed: int = 0,
        robot: RobotSpec | None = None,
        output_dir: Path | None = None,
        instances: dict[str, Plugin] | None = None,
    ) -> None:
        if robot is None:
            from trenchbot.core.profile import RobotSpec

            robot = RobotSpec()
        self.clock = clock or SimulatedClock()
        self.seed = seed
        self.robot = robot
        self.output_dir = output_dir
        self.instances: dict[str, Plugin] = instances if instances is not None else {}
        self.log = logging.getLogger("trenchbot")
        self.outbox: list[tuple[str, Message]] = []
        self.stop_reason: str | None = None

    def request_stop(self, reason: str) -> None:
        """End the run after the current tick (a mission that is done, a log that ended).

        The first reason given is kept and reported in the summary as ``stop_reason``.
        """
        if self.stop_reason is None:
            self.stop_reason = reason

    def publish(self, source: str, message: Message) -> None:
        """Hand a diagnostic message (a global path, DWA candidates...) to the run's observers.

        The runtime delivers the outbox to observers after each tick; nothing else consumes it.
        """
        self.outbox.append((source, message))

    def drain_outbox(self) -> list[tuple[str, Message]]:
        out, self.outbox = self.outbox, []
        return out

    def rng(self, key: str) -> np.random.Generator:
        digest = hashlib.sha256(f"{self.seed}:{key}".encode()).digest()
        return np.random.default_rng(int.from_bytes(digest[:8], "little"))

    def instance(self, instance_id: str, cls: type[P]) -> P:
        from trenchbot.core.errors import ConfigError

        try:
            found = self.instances[instance_id]
        except KeyError:
            known = ", ".join(sorted(self.instances)) or "none"
            raise ConfigError(f"no plugin instance {instance_id!r} in this run (instances: {known})") from None
        if not isinstance(found, cls):
            raise ConfigError(
                f"instance {instance_id!r} is a {type(found).__name__}, expected a {cls.__name__}"
            )
        return found
