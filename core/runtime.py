"""The runtime: builds a profile's plugin instances, brings them up and down in order, runs the loop.

Bring-up is ``configure`` for every instance in profile order (devices, perception, slam, planner,
controllers, fusion, observers), then ``activate`` in the same order. Shut-down, whatever the
cause (end of mission, Ctrl-C, a device error), first commands the chassis to stop, then
deactivates and closes every instance in reverse order; errors during shut-down are collected,
never allowed to stop the rest of it.

The loop runs at the mission's control rate on the profile's clock. Every tick:

1. each device's ``read(t)`` returns the messages due by ``t``; they are merged in stamp order;
2. each message goes to the observers, to every perception stage whose ``inputs`` match (their
   outputs travel on downstream), and to the SLAM plugin;
3. the stale-input guard (``core.safety``) checks the age of every control input from its message
   stamp; while a required one is older than its ``max_age_s`` the robot waits for sensors (zero
   speed, the fusion policy is not stepped), a :class:`~trenchbot.core.messages.SensorWait` goes to
   the observers on entering and leaving, and the summary's ``safety`` block counts the stops;
4. otherwise the fusion policy (if any) computes the command, which the chassis executes.

In a closed-loop run (a fusion policy and a chassis), a control-input message (scan, depth image,
IMU sample, odometry) from a device whose stamp is not newer than the last one from that device is
dropped and counted (``safety.repeated_stamps_dropped``): a frozen driver that repeats its last message
must not feed SLAM the same data twice. An IMU
sample or odometry message that no real sensor could produce (``InputGuard.implausible``: non-finite,
beyond an IMU's full scale, an odometry jump faster than the robot) is dropped and counted too
(``safety.invalid_dropped``): it is not fresh data, and the guard stops the robot when no valid one comes.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from trenchbot.core import jsonout
from trenchbot.core.clock import Clock, SimulatedClock, WallClock
from trenchbot.core.context import RuntimeContext
from trenchbot.core.errors import ConfigError, DeviceError, LifecycleError, TrenchbotError
from trenchbot.core.fileio import atomic_write_text
from trenchbot.core.kinds import (
    Actuator,
    ControlInput,
    Device,
    FusionPolicy,
    Observer,
    Perception,
    RunInfo,
    Slam,
)
from trenchbot.core.messages import (
    DepthImage,
    FusedScan,
    Header,
    ImuSample,
    LaserScan,
    Message,
    Pose2D,
    PoseStamped,
    SensorWait,
    TrackCommand,
    VelocityCommand,
    WheelOdometry,
    is_ground_truth,
    stamp_of,
)
from trenchbot.core.plugin import LifecycleState, Plugin
from trenchbot.core.profile import Profile
from trenchbot.core.registry import PluginRegistry, default_registry
from trenchbot.core.safety import InputGuard

log = logging.getLogger("trenchbot.runtime")

ProgressCallback = Callable[[float, float], None]


@dataclass
class RunSummary:
    status: str = "created"  # completed | stopped | interrupted | error
    error: str | None = None
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    ticks: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    shutdown_errors: list[str] = field(default_factory=list)
    observer_errors: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k != "extra"}
        out.update(self.extra)
        return out


class ObserverBus:
    """Delivers messages to observers without letting them stop or (on the wall clock) slow the run.

    Inline delivery keeps simulated runs deterministic; threaded delivery (wall clock) puts
    messages on a bounded queue drained by one thread and counts what it had to drop.
    """

    def __init__(self, observers: Sequence[tuple[str, Observer]], *, threaded: bool, maxsize: int = 10_000) -> None:
        self.observers = list(observers)
        self.errors: list[str] = []
        self.dropped = 0
        self._threaded = threaded and bool(self.observers)
        self._queue: queue.Queue[tuple[str, Message] | None] = queue.Queue(maxsize=maxsize)
        self._thread: threading.Thread | None = None
        if self._threaded:
            self._thread = threading.Thread(target=self._drain, name="trenchbot-observers", daemon=True)
            self._thread.start()

    def publish(self, source: str, message: Message) -> None:
        if not self.observers:
            return
        if self._threaded:
            try:
                self._queue.put_nowait((source, message))
            except queue.Full:
                self.dropped += 1
        else:
            self._deliver(source, message)

    def _deliver(self, source: str, message: Message) -> None:
        for iid, observer in list(self.observers):
            try:
                observer.on_message(source, message)
            except Exception as exc:
                self.errors.append(f"observer {iid!r} raised {type(exc).__name__}: {exc}; dropped")
                self.observers = [(i, o) for i, o in self.observers if i != iid]

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._deliver(*item)

    def close(self) -> None:
        if self._thread is not None:
            try:
                self._queue.put(None, timeout=1.0)
            except queue.Full:  # a stuck observer: the daemon thread is left behind, the run still ends
                self.errors.append("observer thread did not drain its queue; left behind")
            else:
                self._thread.join(timeout=5.0)
            self._thread = None


class Runtime:
    """One run of one profile. Use as a context manager or call :meth:`run`."""

    def __init__(
        self,
        profile: Profile,
        *,
        registry: PluginRegistry | None = None,
        output_dir: Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.profile = profile
        self.registry = registry or default_registry()
        self.output_dir = Path(output_dir) if output_dir else None
        if clock is None:
            clock = SimulatedClock() if profile.clock == "simulated" else WallClock()
        self.clock = clock
        self.context = RuntimeContext(
            clock=clock, seed=profile.seed, robot=profile.robot, output_dir=self.output_dir
        )
        self.instances: dict[str, Plugin] = self.context.instances
        self.order: list[str] = []
        self.devices: list[tuple[str, Device]] = []
        self.perception: list[tuple[str, Perception]] = []
        self.slam: Slam | None = None
        self.fusion: FusionPolicy | None = None
        self.observers: list[tuple[str, Observer]] = []
        self.chassis: Actuator | None = None
        self.summary = RunSummary()
        self.last_command = VelocityCommand(0.0, 0.0, 0.0)
        self.latest_scan: LaserScan | None = None
        self.latest_pose: Pose2D | None = None
        self.guard = InputGuard(profile.mission.safety, control_rate_hz=profile.mission.control_rate_hz)
        self._counts: Counter[str] = Counter()
        self._bus: ObserverBus | None = None
        self._stop_requested = False
        self._interrupted = False
        self._slam_scan_source: str | None = None  # perception stage whose scans SLAM uses; None = devices
        self.info: RunInfo | None = None

    # ------------------------------------------------------------------ build

    def build(self) -> None:
        """Instantiate every enabled plugin of the profile (no lifecycle calls yet)."""
        try:
            for key_path, kind, spec in self.profile.instances():
                if not spec.enabled:
                    continue
                iid = key_path.split(".", 1)[1] if "." in key_path else key_path
                if iid in self.instances:
                    raise ConfigError(f"instance id {iid!r} is used twice", key_path=key_path)
                cls = self.registry.get(kind, spec.type)
                instance = cls(spec.params, context=self.context, instance_id=iid)
                self.instances[iid] = instance
                self.order.append(iid)
                self._sort(iid, instance)
        except BaseException:
            self._close_all()
            raise
        if self.profile.chassis is not None:
            chassis = self.instances.get(self.profile.chassis)
            if not isinstance(chassis, Actuator):
                self._close_all()
                raise ConfigError(
                    f"device {self.profile.chassis!r} cannot drive the tracks (not an Actuator)", key_path="chassis"
                )
            self.chassis = chassis
        feeders = [iid for iid, stage in self.perception if stage.feeds_slam or FusedScan in stage.outputs]
        self._slam_scan_source = feeders[-1] if feeders else None
        self.guard.fuses_depth = any(FusedScan in stage.outputs for _, stage in self.perception)

    def _sort(self, iid: str, instance: Plugin) -> None:
        if isinstance(instance, Device):
            self.devices.append((iid, instance))
        elif isinstance(instance, Perception):
            self.perception.append((iid, instance))
        elif isinstance(instance, Slam):
            self.slam = instance
        elif isinstance(instance, FusionPolicy):
            self.fusion = instance
        elif isinstance(instance, Observer):
            self.observers.append((iid, instance))

    # ------------------------------------------------------------------ lifecycle

    def bring_up(self) -> None:
        """configure all, then activate all, in profile order; on failure, shut down what is up."""
        if not self.order:
            self.build()
        try:
            for iid in self.order:
                self._step(iid, "configure")
            for iid in self.order:
                self._step(iid, "activate")
        except BaseException:
            self.shut_down()
            raise

    def _step(self, iid: str, action: str) -> None:
        plugin = self.instances[iid]
        try:
            getattr(plugin, action)()
        except TrenchbotError:
            raise
        except Exception as exc:
            raise LifecycleError(
                f"{plugin.kind} {iid!r} ({plugin.name}) failed to {action}: {type(exc).__name__}: {exc}"
            ) from exc

    def stop_motors(self) -> None:
        if self.chassis is None or self.chassis.state is LifecycleState.CLOSED:
            return
        try:
            self.chassis.stop()
        except Exception as exc:
            self.summary.shutdown_errors.append(f"stopping chassis {self.chassis.instance_id!r}: {exc}")

    def shut_down(self) -> None:
        """Motors first, then deactivate and close everything in reverse order."""
        self.stop_motors()
        for iid in reversed(self.order):
            plugin = self.instances[iid]
            if plugin.state is LifecycleState.ACTIVE:
                try:
                    plugin.deactivate()
                except Exception as exc:
                    self.summary.shutdown_errors.append(f"deactivating {iid!r}: {type(exc).__name__}: {exc}")
        self._close_all()
        if self._bus is not None:
            self._bus.close()

    def _close_all(self) -> None:
        for iid in reversed(self.order):
            plugin = self.instances[iid]
            try:
                plugin.close()
            except Exception as exc:
                self.summary.shutdown_errors.append(f"closing {iid!r}: {type(exc).__name__}: {exc}")

    def request_stop(self, *, interrupted: bool = False) -> None:
        """Ask the loop to end after the current tick (thread-safe; safe in a signal handler).

        ``interrupted``: the operator stopped the run (Ctrl-C); its status is then "interrupted".
        """
        self._interrupted = self._interrupted or interrupted
        self._stop_requested = True

    # ------------------------------------------------------------------ run

    def run(self, *, duration_s: float | None = None, progress: ProgressCallback | None = None) -> RunSummary:
        """Bring up, loop until the mission ends, shut down. Returns the summary (also on error)."""
        duration = duration_s if duration_s is not None else self.profile.mission.duration_s
        wall_start = time.perf_counter()
        resolved = self.profile.resolved_dict()
        self.info = RunInfo(
            profile_name=self.profile.name,
            seed=self.profile.seed,
            output_dir=str(self.output_dir) if self.output_dir else None,
            simulated=self.clock.simulated,
            resolved_profile=resolved,
        )
        if self.output_dir is not None:
            try:
                self.output_dir.mkdir(parents=True, exist_ok=True)
                atomic_write_text(self.output_dir / "profile.yaml", yaml.safe_dump(resolved, sort_keys=False))
            except OSError as exc:
                raise ConfigError(
                    f"cannot write the run's output folder: {exc.strerror or exc}", source=str(self.output_dir)
                ) from None
        try:
            self.bring_up()
            self._bus = ObserverBus(self.observers, threaded=not self.clock.simulated)
            for _, observer in self.observers:
                observer.on_run_start(self.info)
            self.registry.hook.trenchbot_run_start(info=self.info)
            self.summary.status = "running"
            self._loop(duration, progress)
            self.summary.status = "stopped" if self._stop_requested else "completed"
            if self._interrupted:
                self.summary.status = "interrupted"
                self.summary.error = "interrupted (Ctrl-C)"
            if self.context.stop_reason is not None:
                self.summary.extra["stop_reason"] = self.context.stop_reason
        except KeyboardInterrupt:
            self.summary.status = "interrupted"
            self.summary.error = "interrupted (Ctrl-C)"
        except DeviceError as exc:
            self.summary.status = "error"
            self.summary.error = f"device error: {exc}"
        except TrenchbotError as exc:
            self.summary.status = "error"
            self.summary.error = str(exc)
        except Exception as exc:
            self.summary.status = "error"
            self.summary.error = f"{type(exc).__name__}: {exc}"
            log.exception("run failed")
        finally:
            self.stop_motors()
            self._finish(wall_start)
        return self.summary

    def _finish(self, wall_start: float) -> None:
        self.summary.sim_time_s = self.clock.now()
        self.summary.messages = dict(self._counts)
        if self.slam is not None and self.slam.state is LifecycleState.ACTIVE:
            self.summary.extra["slam"] = self._safe(self.slam.instance_id, self.slam.metrics)
        if self.fusion is not None and self.fusion.state is LifecycleState.ACTIVE:
            self.summary.extra["navigation"] = self._safe(self.fusion.instance_id, self.fusion.stats)
        if self.fusion is not None and self.chassis is not None:
            self.summary.extra["safety"] = self.guard.report(self.clock.now())
        for iid in self.order:
            plugin = self.instances[iid]
            if plugin.state is LifecycleState.ACTIVE:
                figures = self._safe(iid, plugin.report)
                faults = figures.pop("faults", None)  # one entry per faulty device, merged
                if isinstance(faults, dict):
                    self.summary.extra.setdefault("faults", {}).update(faults)
                self.summary.extra.update(figures)
        summary_dict = self.summary.as_dict()
        for iid, observer in self.observers:
            if observer.state is LifecycleState.ACTIVE:
                try:
                    observer.on_run_end(summary_dict)
                except Exception as exc:
                    self.summary.observer_errors.append(f"observer {iid!r} on_run_end: {exc}")
        if self.info is not None:
            try:
                self.registry.hook.trenchbot_run_end(info=self.info, summary=summary_dict)
            except Exception as exc:
                self.summary.observer_errors.append(f"trenchbot_run_end hook: {exc}")
        self.shut_down()
        if self._bus is not None:
            self.summary.observer_errors += self._bus.errors
            if self._bus.dropped:
                self.summary.observer_errors.append(f"{self._bus.dropped} messages dropped by a slow observer")
        self.summary.wall_time_s = time.perf_counter() - wall_start
        if self.output_dir is not None:
            atomic_write_text(self.output_dir / "summary.json", jsonout.dumps(self.summary.as_dict(), indent=2, default=str))

    def _safe(self, iid: str, method: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        try:
            return dict(method())
        except Exception as exc:
            self.summary.observer_errors.append(f"{iid!r} {method.__name__}() raised {type(exc).__name__}: {exc}")
            return {}

    def _loop(self, duration: float, progress: ProgressCallback | None) -> None:
        dt = 1.0 / self.profile.mission.control_rate_hz
        start = self.clock.now()
        tick = 0
        while not self._stop_requested and self.context.stop_reason is None:
            t = start + (tick + 1) * dt
            if t - start > duration + 1e-9:
                break
            self.clock.sleep_until(t)
            self.tick(t)
            tick += 1
            self.summary.ticks = tick
            if progress is not None:
                progress(t - start, duration)
            if self.profile.mission.stop_when_finished and self.devices and self._all_finite_done():
                break

    def _all_finite_done(self) -> bool:
        finite = [device for _, device in self.devices if device.finite]
        return bool(finite) and all(device.finished() for device in finite)

    def tick(self, t: float) -> None:
        """One control cycle at time ``t``."""
        batch: list[tuple[float, int, str, Message]] = []
        for order, (iid, device) in enumerate(self.devices):
            for message in device.read(t):
                batch.append((stamp_of(message), order, iid, message))
        batch.sort(key=lambda item: (item[0], item[1]))
        for _, _, iid, message in batch:
            self.dispatch(iid, message, from_device=True)
        if self.fusion is not None and self.chassis is not None:
            pose = self.latest_pose
            if pose is not None:
                was_waiting = self.guard.waiting
                if self.guard.check(t):
                    if not was_waiting:
                        self._publish_wait(t, waiting=True)
                    self.command(VelocityCommand(t, 0.0, 0.0))
                else:
                    if was_waiting:
                        self._publish_wait(t, waiting=False)
                    command = self.fusion.step(
                        ControlInput(stamp=t, pose=pose, velocity=self.last_command, path=None,
                                     scan=self.latest_scan, stamps=self.guard.stamps())
                    )
                    self.command(command)
        if self.context.outbox:
            for source, message in self.context.drain_outbox():
                self._counts[source] += 1
                if self._bus is not None:
                    self._bus.publish(source, message)

    def _publish_wait(self, t: float, *, waiting: bool) -> None:
        stop = self.guard.stops[-1]
        if waiting:
            reason = "waiting for sensors: " + ", ".join(f"{n} {a:.2f} s old" for n, a in zip(stop.inputs, stop.ages,
                                                                                             strict=True))
        else:
            reason = f"sensors fresh again after {t - stop.detected:.2f} s"
        message = SensorWait(Header(t, "runtime"), waiting, tuple(stop.inputs), tuple(round(a, 3) for a in stop.ages),
                             reason)
        self._counts["runtime"] += 1
        if self._bus is not None:
            self._bus.publish("runtime", message)

    def _control_input(self, source: str, message: Message, *, from_device: bool) -> bool:
        """Record the stamp of a control input; False for a device message to drop (a repeated stamp, an
        implausible IMU or odometry reading; closed-loop runs only)."""
        name: str | None = None
        if isinstance(message, FusedScan):
            name = "fused_scan"
        elif from_device and isinstance(message, LaserScan):
            name = "scan"
        elif from_device and isinstance(message, DepthImage):
            name = "depth"
        elif isinstance(message, ImuSample):
            name = "imu"
        elif isinstance(message, WheelOdometry):
            name = "odometry"
        if name is None:
            return True
        stamp = stamp_of(message)
        if not from_device or self.fusion is None or self.chassis is None:  # no closed loop: record only
            self.guard.seen(name, source, stamp)
            return True
        if not self.guard.is_new(name, source, stamp):
            self.guard.repeated_dropped += 1
            return False
        problem = self.guard.implausible(source, message, self.profile.robot)
        if problem is not None:
            self.guard.invalid_dropped += 1
            if self.guard.invalid_dropped == 1:
                log.warning("%s: %s at t = %.3f s %s: dropped (counted in safety.invalid_dropped)",
                            source, type(message).__name__, stamp, problem)
            return False
        self.guard.seen(name, source, stamp)
        return True

    def command(self, command: VelocityCommand) -> None:
        if self.chassis is None:
            return
        self.last_command = command
        self.chassis.send(TrackCommand.from_velocity(command, self.profile.robot.track_width))
        if self._bus is not None:
            self._bus.publish("runtime", command)

    def dispatch(self, source: str, message: Message, *, from_device: bool = False, after: int = -1) -> None:
        """Route one message to observers, downstream perception stages and SLAM."""
        if not self._control_input(source, message, from_device=from_device):
            return
        self._counts[source] += 1
        if self._bus is not None:
            self._bus.publish(source, message)
        if is_ground_truth(message):
            if isinstance(message, PoseStamped):  # evaluation only: the safety report's travel on stale data
                self.guard.ground_truth(message.header.stamp, message.pose.x, message.pose.y)
            return  # observers see it, no algorithm does
        for index, (iid, stage) in enumerate(self.perception):
            if index <= after or not isinstance(message, stage.inputs):
                continue
            for output in stage.process(message):
                self.dispatch(iid, output, after=index)
        scan = message if isinstance(message, (LaserScan, FusedScan)) else None
        slam_scan = scan is not None and (
            (from_device and self._slam_scan_source is None) or source == self._slam_scan_source
        )
        if scan is not None and slam_scan:
            self.latest_scan = scan.scan if isinstance(scan, FusedScan) else scan
        slam = self.slam
        if slam is None:
            return
        if scan is not None:
            if slam_scan:
                self._slam_scan(slam, scan)
            return  # other scans (raw LIDAR under a fusion stage, pseudo-laser) are not SLAM input
        if isinstance(message, ImuSample):
            slam.add_imu(message)
        elif isinstance(message, WheelOdometry):
            slam.add_odometry(message)
        else:
            slam.add_message(message)

    def _slam_scan(self, slam: Slam, scan: LaserScan | FusedScan) -> None:
        estimate = slam.add_scan(scan)
        self.latest_pose = estimate.pose
        self.guard.seen("pose", slam.instance_id, estimate.header.stamp)
        self._counts[slam.instance_id] += 1
        if self._bus is not None:
            self._bus.publish(slam.instance_id, estimate)

    # ------------------------------------------------------------------ context manager

    def __enter__(self) -> Runtime:
        self.bring_up()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shut_down()
