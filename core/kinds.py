"""The interface of each plugin kind. Implementations live under ``plugins/``; core imports none.

The runtime calls these methods directly on the data path; pluggy hooks are only for discovery
and run events (see ``hookspecs``).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from trenchbot.core.messages import (
    FloatArray,
    FusedScan,
    ImuSample,
    LaserScan,
    Message,
    OccupancyGrid,
    Path,
    Pose2D,
    PoseStamped,
    TrackCommand,
    VelocityCommand,
    WheelOdometry,
)
from trenchbot.core.plugin import Plugin, PluginKind

# --------------------------------------------------------------------------- devices


class Device(Plugin, abc.ABC):
    """A source of messages: hardware driver, simulator fake, or log replay.

    ``read(until)`` returns every message stamped up to ``until`` (runtime clock) that has not
    been returned before, in stamp order. A hardware driver reads on a thread and drains its queue
    here; a simulator fake renders the messages due; a replay device yields the next log entries.
    A device that fails raises a :class:`~trenchbot.core.errors.DeviceError`.
    """

    kind: ClassVar[PluginKind] = PluginKind.DEVICE
    #: True for sources that end (logs); the run stops when every finite device has finished.
    finite: ClassVar[bool] = False

    @abc.abstractmethod
    def read(self, until: float) -> Sequence[Message]: ...

    def finished(self) -> bool:
        """True when a finite source (a log) has nothing more to give."""
        return False


class Actuator(Device, abc.ABC):
    """A device that moves the robot (the chassis). ``stop`` must work from any state."""

    @abc.abstractmethod
    def send(self, command: TrackCommand) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...


# --------------------------------------------------------------------------- perception


class Perception(Plugin, abc.ABC):
    """Turns messages into derived messages (depth -> pseudo-laser, scan fusion, attitude).

    ``inputs`` lists the message types it wants; the runtime hands it each such message (from
    devices and from earlier perception stages) and forwards what it returns downstream.

    ``feeds_slam`` marks a stage whose scans (``LaserScan`` or ``FusedScan``) replace the LIDAR's
    as SLAM's input (a de-skew or a fusion stage). When several stages do, the last in profile
    order wins; when none does, SLAM gets the scans that devices produce.
    """

    kind: ClassVar[PluginKind] = PluginKind.PERCEPTION
    inputs: ClassVar[tuple[type, ...]] = ()
    outputs: ClassVar[tuple[type, ...]] = ()
    feeds_slam: ClassVar[bool] = False

    @abc.abstractmethod
    def process(self, message: Message) -> Sequence[Message]: ...


# --------------------------------------------------------------------------- slam


class Slam(Plugin, abc.ABC):
    """Localisation and mapping from scans, IMU and wheel odometry.

    ``add_scan`` returns the pose estimate at the scan's stamp (``map`` frame). ``trajectory``
    returns one (optimised) pose for every scan added, in order.
    """

    kind: ClassVar[PluginKind] = PluginKind.SLAM

    @abc.abstractmethod
    def add_scan(self, scan: LaserScan | FusedScan) -> PoseStamped: ...

    def add_imu(self, sample: ImuSample) -> None:
        """IMU samples, in stamp order. Ignored by SLAM methods that do not use an IMU."""

    def add_odometry(self, odometry: WheelOdometry) -> None:
        """Wheel odometry, in stamp order. Ignored by SLAM methods that do not use it."""

    def add_message(self, message: Message) -> None:
        """Any other message (e.g. an attitude estimate); ignored by default."""

    @abc.abstractmethod
    def pose(self) -> PoseStamped | None: ...

    @abc.abstractmethod
    def map(self) -> OccupancyGrid: ...

    @abc.abstractmethod
    def trajectory(self) -> list[PoseStamped]: ...

    def metrics(self) -> dict[str, Any]:
        return {}

    def degraded(self) -> bool:
        """True while the front end cannot register scans and carries the pose on odometry."""
        return False


# --------------------------------------------------------------------------- planners


@dataclass(slots=True)
class PlanResult:
    """What a planner returns. ``cells`` is the path as (row, col) grid cells, ``path`` in metres.

    ``reason`` says why no path was found. ``stats`` holds planner-specific figures.
    """

    found: bool
    path: Path | None = None
    cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    length: float = float("inf")
    time_ms: float = 0.0
    expanded: int = 0
    inflections: int = 0
    min_clearance: float = float("nan")
    corner_cuts: int = 0
    fallback_used: bool = False
    reason: str = ""
    stats: dict[str, Any] = field(default_factory=dict)


class Planner(Plugin, abc.ABC):
    """A global planner on an occupancy grid (or a costmap built from one)."""

    kind: ClassVar[PluginKind] = PluginKind.PLANNER

    @abc.abstractmethod
    def plan(self, grid: OccupancyGrid, start: Pose2D, goal: Pose2D) -> PlanResult: ...


# --------------------------------------------------------------------------- controllers


@dataclass(slots=True)
class ControlInput:
    """Everything a controller may use in one control cycle.

    ``stamps`` holds the message stamp (run clock) of the latest control input of each kind the runtime
    has received (``pose``, ``scan``, ``fused_scan``, ``odometry``, ``imu``, ``depth``): ``stamp - stamps[k]``
    is that input's age. The runtime only steps a fusion policy while every required input is fresh
    (see ``core.safety``).
    """

    stamp: float
    pose: Pose2D
    velocity: VelocityCommand
    path: Path | None
    scan: LaserScan | None = None
    obstacles: FloatArray | None = None  # (N, 2) obstacle points in the map frame
    stamps: dict[str, float] = field(default_factory=dict)


class Controller(Plugin, abc.ABC):
    """A local planner or path tracker: one velocity command per control cycle."""

    kind: ClassVar[PluginKind] = PluginKind.CONTROLLER

    @abc.abstractmethod
    def compute(self, inputs: ControlInput) -> VelocityCommand: ...

    def reset(self) -> None:
        """Forget internal state (integrators, last command) before a new path."""


class FusionPolicy(Plugin, abc.ABC):
    """Decides each control cycle whether to track the global path or run the local planner.

    It owns the navigation of one mission: given the global path, the tracker and the local
    planner instances, it returns the command for this cycle.
    """

    kind: ClassVar[PluginKind] = PluginKind.FUSION

    @abc.abstractmethod
    def step(self, inputs: ControlInput) -> VelocityCommand: ...

    def stats(self) -> dict[str, Any]:
        return {}


# --------------------------------------------------------------------------- observers


@dataclass(slots=True)
class RunInfo:
    """Told to observers when a run starts."""

    profile_name: str
    seed: int
    output_dir: str | None
    simulated: bool
    resolved_profile: dict[str, Any]


class Observer(Plugin):
    """Sees every message of a run (recorders, mission monitors, metrics).

    Observers must not block: the runtime calls ``on_message`` on the data path. An observer
    that raises is reported once and then dropped, never stopping the run.
    """

    kind: ClassVar[PluginKind] = PluginKind.OBSERVER

    def on_run_start(self, info: RunInfo) -> None:
        """Called once, after every plugin is active."""

    def on_message(self, source: str, message: Message) -> None:
        """Called for every message, with the instance id that produced it."""

    def on_run_end(self, summary: dict[str, Any]) -> None:
        """Called once, before plugins are closed, with the run's summary."""


KIND_BASES: dict[PluginKind, type[Plugin]] = {
    PluginKind.DEVICE: Device,
    PluginKind.PERCEPTION: Perception,
    PluginKind.SLAM: Slam,
    PluginKind.PLANNER: Planner,
    PluginKind.CONTROLLER: Controller,
    PluginKind.FUSION: FusionPolicy,
    PluginKind.OBSERVER: Observer,
}
