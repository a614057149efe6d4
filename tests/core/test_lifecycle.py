"""Lifecycle order, and shut-down on errors, with plugins that fail on purpose."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import pytest
from pydantic import Field
from trenchbot.core.errors import LifecycleError
from trenchbot.core.kinds import Actuator, Device, Observer, Slam
from trenchbot.core.messages import (
    Header,
    LaserScan,
    Message,
    OccupancyGrid,
    Pose2D,
    PoseStamped,
    TrackCommand,
)
from trenchbot.core.plugin import LifecycleState, PluginConfig

EVENTS: list[str] = []


class _Recording:
    """Mixin: records each lifecycle step as 'instance:step', fails where told."""

    class Config(PluginConfig):
        fail_on: str | None = None
        fail_read_at: float | None = Field(None, description="raise from read() at this time")

    def _record(self, step: str) -> None:
        EVENTS.append(f"{self.instance_id}:{step}")  # type: ignore[attr-defined]
        if self.config.fail_on == step:  # type: ignore[attr-defined]
            raise RuntimeError(f"{self.instance_id} fails in {step}")  # type: ignore[attr-defined]

    def on_configure(self) -> None:
        self._record("configure")

    def on_activate(self) -> None:
        self._record("activate")

    def on_deactivate(self) -> None:
        self._record("deactivate")

    def on_close(self) -> None:
        self._record("close")


class RecDevice(_Recording, Device):
    """Test device that records its lifecycle."""

    name: ClassVar[str] = "rec-device"
    Config = _Recording.Config

    def read(self, until: float) -> Sequence[Message]:
        if self.config.fail_read_at is not None and until >= self.config.fail_read_at:
            from trenchbot.core.errors import DeviceError

            raise DeviceError(f"{self.instance_id} unplugged")
        return []


class RecChassis(_Recording, Actuator):
    """Test chassis that records its lifecycle, commands and stops."""

    name: ClassVar[str] = "rec-chassis"
    Config = _Recording.Config

    def send(self, command: TrackCommand) -> None:
        EVENTS.append(f"{self.instance_id}:send")

    def stop(self) -> None:
        EVENTS.append(f"{self.instance_id}:stop")

    def read(self, until: float) -> Sequence[Message]:
        return []


class RecSlam(_Recording, Slam):
    """Test SLAM that records its lifecycle."""

    name: ClassVar[str] = "rec-slam"
    Config = _Recording.Config

    def add_scan(self, scan: object) -> PoseStamped:
        return PoseStamped(Header(0.0, "map"), Pose2D())

    def pose(self) -> PoseStamped | None:
        return None

    def map(self) -> OccupancyGrid:
        import numpy as np

        return OccupancyGrid(0.1, Pose2D(), np.zeros((1, 1)))

    def trajectory(self) -> list[PoseStamped]:
        return []


class RecObserver(_Recording, Observer):
    """Test observer that records its lifecycle."""

    name: ClassVar[str] = "rec-observer"
    Config = _Recording.Config


@pytest.fixture(autouse=True)
def _plugins(register_plugin):
    EVENTS.clear()
    register_plugin(RecDevice, RecChassis, RecSlam, RecObserver)


def profile(**fail: dict) -> dict:
    def spec(kind: str, iid: str) -> dict:
        return {"type": kind, "params": fail.get(iid, {})}

    return {
        "name": "lifecycle",
        "devices": {"a": spec("rec-device", "a"), "wheels": spec("rec-chassis", "wheels"), "b": spec("rec-device", "b")},
        "chassis": "wheels",
        "slam": spec("rec-slam", "slam"),
        "observers": {"watch": spec("rec-observer", "watch")},
        "mission": {"duration_s": 1.0},
    }


def steps(step: str) -> list[str]:
    return [e.split(":")[0] for e in EVENTS if e.endswith(":" + step)]


ORDER = ["a", "wheels", "b", "slam", "watch"]


def test_bring_up_configures_all_then_activates_all_in_profile_order(make_runtime):
    summary = make_runtime(profile()).run()
    assert summary.status == "completed", summary.error
    configure_end = max(i for i, e in enumerate(EVENTS) if e.endswith(":configure"))
    activate_start = min(i for i, e in enumerate(EVENTS) if e.endswith(":activate"))
    assert configure_end < activate_start
    assert steps("configure") == ORDER
    assert steps("activate") == ORDER
    assert steps("deactivate") == ORDER[::-1]
    assert steps("close") == ORDER[::-1]


def test_motors_stop_before_anything_is_deactivated(make_runtime):
    make_runtime(profile()).run()
    first_stop = EVENTS.index("wheels:stop")
    first_deactivate = next(i for i, e in enumerate(EVENTS) if e.endswith(":deactivate"))
    assert first_stop < first_deactivate


@pytest.mark.parametrize("failing", ORDER)
def test_failure_in_activate_shuts_down_everything_that_was_configured(make_runtime, failing):
    summary = make_runtime(profile(**{failing: {"fail_on": "activate"}})).run()
    assert summary.status == "error"
    assert failing in summary.error and "activate" in summary.error
    activated = ORDER[: ORDER.index(failing)]
    assert steps("deactivate") == activated[::-1]  # only those that became active
    assert steps("close") == ORDER[::-1]  # everyone is closed
    assert "wheels:stop" in EVENTS


@pytest.mark.parametrize("failing", ORDER)
def test_failure_in_configure_closes_every_instance(make_runtime, failing):
    summary = make_runtime(profile(**{failing: {"fail_on": "configure"}})).run()
    assert summary.status == "error"
    assert steps("activate") == []
    assert steps("close") == ORDER[::-1]


def test_device_error_mid_run_stops_motors_first_and_closes_all(make_runtime):
    summary = make_runtime(profile(b={"fail_read_at": 0.5})).run()
    assert summary.status == "error"
    assert "device error" in summary.error and "b unplugged" in summary.error
    assert 0.4 < summary.sim_time_s < 0.6
    stop = EVENTS.index("wheels:stop")
    assert all(EVENTS.index(f"{iid}:deactivate") > stop for iid in ORDER)
    assert steps("close") == ORDER[::-1]


def test_error_during_shutdown_does_not_stop_the_rest(make_runtime):
    summary = make_runtime(profile(slam={"fail_on": "deactivate"}, a={"fail_on": "close"})).run()
    assert summary.status == "completed"
    assert steps("close") == ORDER[::-1]
    assert any("slam" in e for e in summary.shutdown_errors)
    assert any("'a'" in e for e in summary.shutdown_errors)


def test_keyboard_interrupt_is_a_clean_shutdown(make_runtime, monkeypatch):
    runtime = make_runtime(profile())

    def interrupt(t: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(runtime, "tick", interrupt)
    summary = runtime.run()
    assert summary.status == "interrupted"
    assert EVENTS.index("wheels:stop") < EVENTS.index("watch:deactivate")
    assert steps("close") == ORDER[::-1]


def test_observer_that_raises_is_dropped_not_fatal(make_runtime, register_plugin):
    class Broken(Observer):
        """Raises on every message."""

        name: ClassVar[str] = "broken-observer"

        def on_message(self, source, message):
            raise ValueError("boom")

    class Scanner(Device):
        """Emits one scan per read."""

        name: ClassVar[str] = "one-scan"

        def read(self, until):
            import numpy as np

            return [LaserScan(Header(until, "laser"), 0, 1, 0.5, 0, 0.1, 0.1, 10, np.ones(3))]

    register_plugin(Broken, Scanner)
    prof = profile()
    prof["observers"]["bad"] = {"type": "broken-observer"}
    prof["devices"]["scanner"] = {"type": "one-scan"}
    summary = make_runtime(prof).run()
    assert summary.status == "completed"
    assert len([e for e in summary.observer_errors if "boom" in e]) == 1
    assert summary.messages["scanner"] == 10


def test_lifecycle_order_is_enforced():
    dev = RecDevice({})
    with pytest.raises(LifecycleError, match="cannot activate in state 'created'"):
        dev.activate()
    dev.configure()
    with pytest.raises(LifecycleError):
        dev.configure()
    dev.activate()
    dev.close()
    assert dev.state is LifecycleState.CLOSED
    dev.close()  # idempotent
    assert steps("close") == ["rec-device"]


def test_plugin_reports_are_merged_into_the_summary(make_runtime, register_plugin, tmp_path):
    import json

    class Reporter(Device):
        """Reports a figure at the end of the run."""

        name: ClassVar[str] = "reporter"

        def read(self, until):
            self.last = until
            return []

        def report(self):
            return {"collisions": 0, "last_read": self.last}

    register_plugin(Reporter)
    prof = profile()
    prof["devices"]["rep"] = {"type": "reporter"}
    runtime = make_runtime(prof, output_dir=tmp_path / "out")
    summary = runtime.run()
    assert summary.as_dict()["collisions"] == 0
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert written["last_read"] == pytest.approx(1.0)


def test_a_plugin_can_end_the_run(make_runtime, register_plugin):
    class Finisher(Device):
        """Ends the run at 0.3 s."""

        name: ClassVar[str] = "finisher"

        def read(self, until):
            if until >= 0.3:
                self.context.request_stop("mission done")
            return []

    register_plugin(Finisher)
    prof = profile()
    prof["devices"]["fin"] = {"type": "finisher"}
    summary = make_runtime(prof).run()
    assert summary.status == "completed"
    assert summary.as_dict()["stop_reason"] == "mission done"
    assert summary.sim_time_s == pytest.approx(0.3)
    assert "wheels:stop" in EVENTS
