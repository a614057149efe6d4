"""The environmental board over Modbus RTU feeds the same inspection pipeline as the simulator's fake."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("minimalmodbus", reason="the env-modbus driver needs minimalmodbus (the 'modbus' extra)")

from trenchbot.core.profile import validate_profile
from trenchbot.core.runtime import Runtime
from trenchbot.plugins.inspection.record import read_record
from trenchbot.plugins.sensors.envboard import registers as reg
from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard


def leak(t: float) -> reg.EnvReading:
    """Clean air for 0.6 s, then a CH4 leak at 16 %LEL and 70 mm of water under the robot."""
    if t < 0.6:
        return reg.EnvReading(0.0, 2.0, 0.0, 20.9, 18.5, 82.0, 0.0, 0, 0)
    return reg.EnvReading(16.0, 2.0, 0.0, 20.9, 18.5, 82.0, 70.0, 0, 0)


def test_modbus_board_readings_raise_alarms_and_reach_the_record(tmp_path: Path) -> None:
    fake = FakeEnvBoard(environment=leak, noise=0.0, update_s=0.05).start()
    try:
        profile = validate_profile({
            "name": "envboard-inspection",
            "clock": "wall",
            "devices": {"env": {"type": "env-modbus", "params": {"port": fake.port, "poll_hz": 10}}},
            "observers": {"monitor": {"type": "inspection-monitor", "params": {"report": False}}},
            "mission": {"duration_s": 2.5, "control_rate_hz": 20},
        })
        runtime = Runtime(profile, output_dir=tmp_path)
        summary = runtime.run()
    finally:
        fake.stop()
    assert summary.status == "completed", summary.error
    monitor = runtime.instances["monitor"]
    raised = {(e.rule, e.level, e.action) for e in monitor.events if e.change == "raised"}
    assert ("ch4", "warning", "stop-and-hold") in raised
    assert ("water_depth", "danger", "do-not-enter") in raised  # 70 mm from the board's millimetres
    record = read_record(tmp_path)
    quantities = {r["quantity"] for r in record.readings if r["source"] == "env"}
    assert quantities >= {"o2", "ch4", "co", "h2s", "temperature", "humidity", "water_depth"}
    assert all(r["chainage_m"] is None for r in record.readings)  # no pose source in this run: not placed
    assert record.complete
