"""The pytest fixtures trenchbot ships for plugin authors (trenchbot.core.testing)."""

from __future__ import annotations

from trenchbot.core.kinds import FusionPolicy
from trenchbot.core.messages import VelocityCommand
from trenchbot.core.plugin import PluginKind


class Forward(FusionPolicy):
    """Drives straight ahead at 0.1 m/s."""

    name = "forward-test"

    def step(self, inputs):
        return VelocityCommand(inputs.stamp, 0.1, 0.0)


def test_recording_chassis_records_commands_and_the_final_stop(recording_chassis, register_plugin, make_runtime):
    register_plugin(Forward)
    runtime = make_runtime({
        "name": "fixtures",
        "devices": {"chassis": {"type": "recording-chassis"}, "lidar": {"type": "loopback-lidar", "params": {"chassis": None}}},
        "chassis": "chassis",
        "slam": {"type": "dead-reckoning"},
        "fusion": {"type": "forward-test"},
        "mission": {"duration_s": 1.0},
    })
    assert runtime.run().status == "completed"
    chassis = runtime.instances["chassis"]
    assert isinstance(chassis, recording_chassis)
    assert len(chassis.commands) == 10 and all(c.left == c.right == 0.1 for c in chassis.commands)
    assert chassis.events[-1] == "stop"


def test_empty_registry_has_no_plugins(empty_registry):
    assert empty_registry.entries() == []
    assert empty_registry.names(PluginKind.SLAM) == []


def test_runtime_context_is_seeded(runtime_context):
    a = runtime_context.rng("x").integers(0, 1 << 30, 4)
    from trenchbot.core.context import RuntimeContext

    assert (RuntimeContext(seed=0).rng("x").integers(0, 1 << 30, 4) == a).all()
    assert not (runtime_context.rng("y").integers(0, 1 << 30, 4) == a).all()
