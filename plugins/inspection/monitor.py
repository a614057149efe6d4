"""The inspection monitor: an observer that watches the payload, raises alarms and writes the record.

It consumes the core messages whatever device produced them (simulator fakes, the environmental
board's Modbus driver, a replay): :class:`GasReading`, :class:`TemperatureReading`,
:class:`HumidityReading`, :class:`WaterLevelReading`, thermal and colour :class:`Image` frames and
:class:`DepthImage`. Each reading is placed at the robot's pose (the SLAM estimate, else the last
odometry or pose message) and its chainage along the route; it goes through the
:class:`~trenchbot.plugins.inspection.alarms.AlarmEngine`, into the crash-safe record
(:mod:`~trenchbot.plugins.inspection.record`) and to subscribers (the mission, the operator view).

Thermal images: ``32FC1`` / ``32FC1`` are degrees Celsius, ``mono16`` / ``16UC1`` are centikelvin
(radiometric FLIR Lepton convention); colour frames (``rgb8``, ``bgr8``) are the HD camera. Which
image is which comes from ``frame_id`` first (``ir_frames`` / ``hd_frames``), then the encoding.
The hot-spot quantity is the image maximum minus the ambient reference (the latest air
temperature reading; the image median when there is none), the "delta-T vs ambient" of NETA MTS.
"""

from __future__ import annotations

import collections
import json
import math
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core import jsonout
from trenchbot.core.kinds import Observer, RunInfo, Slam
from trenchbot.core.messages import (
    GAS_UNITS,
    CameraIntrinsics,
    DepthImage,
    FusedScan,
    GasReading,
    GasSpecies,
    HumidityReading,
    Image,
    LaserScan,
    Message,
    Pose2D,
    PoseStamped,
    SensorWait,
    TemperatureReading,
    WaterLevelReading,
    WheelOdometry,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.inspection.alarms import (
    AlarmEngine,
    AlarmEvent,
    Quantity,
    build_rules,
    summary_alarms,
)
from trenchbot.plugins.inspection.assessment import GradingConfig, Reading, compute_grades, graded_reading
from trenchbot.plugins.inspection.hotspot import locate_hot_spot, locate_with_depth
from trenchbot.plugins.inspection.record import RECORD_DIR, RecordWriter
from trenchbot.plugins.inspection.route import Route

GAS_QUANTITY = {
    GasSpecies.CH4: Quantity.CH4,
    GasSpecies.CO: Quantity.CO,
    GasSpecies.H2S: Quantity.H2S,
    GasSpecies.O2: Quantity.O2,
}
THERMAL_ENCODINGS = {"32FC1", "mono16", "16UC1"}
COLOUR_ENCODINGS = {"rgb8", "bgr8", "rgba8", "bgra8", "mono8"}

Listener = Callable[[str, dict[str, Any]], None]


def thermal_celsius(image: Image) -> np.ndarray:
    """A thermal image in degrees Celsius (module docstring for the encodings)."""
    data = np.asarray(image.data)
    if image.encoding == "32FC1":
        return data.astype(np.float64)
    if image.encoding in ("mono16", "16UC1"):
        return data.astype(np.float64) / 100.0 - 273.15
    raise ValueError(f"not a thermal encoding: {image.encoding!r}")


def colour_rgb(image: Image) -> np.ndarray:
    data = np.asarray(image.data)
    enc = image.encoding
    if enc == "mono8":
        return np.repeat(data[..., None], 3, axis=2).astype(np.uint8)
    rgb = data[..., :3]
    if enc.startswith("bgr"):
        rgb = rgb[..., ::-1]
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def colourise(values: np.ndarray, lo: float | None = None, hi: float | None = None, cmap: str = "inferno") -> np.ndarray:
    """A float image as RGB uint8 through a matplotlib colour map (NaN -> black)."""
    import matplotlib

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    lo = float(np.nanmin(v)) if lo is None and finite.any() else (lo or 0.0)
    hi = float(np.nanmax(v)) if hi is None and finite.any() else (hi or 1.0)
    norm = np.clip((v - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = (matplotlib.colormaps[cmap](np.where(finite, norm, 0.0))[..., :3] * 255).astype(np.uint8)
    rgb[~finite] = 0
    return rgb


class InspectionMonitor(Observer):
    """Watches gas, temperature, humidity, water and IR; raises alarms; writes the crash-safe record."""

    name: ClassVar[str] = "inspection-monitor"

    class Config(PluginConfig):
        alarms: dict[str, dict[str, Any]] = Field(
            default_factory=dict, description="per-rule overrides of the default alarm rules (rule name -> fields)"
        )
        grading: dict[str, Any] = Field(default_factory=dict, description="GradingConfig fields")
        mission: str | None = Field("fusion", description="instance id of the inspection mission (route, state)")
        route: list[tuple[float, float]] | None = Field(None, description="route polyline when there is no mission")
        route_file: str | None = None
        record_dir: str | None = Field(None, description="record folder; default OUTPUT_DIR/inspection")
        fsync_every_s: float = Field(1.0, ge=0)
        pose_every_s: float = Field(0.5, gt=0)
        map_every_s: float = Field(10.0, gt=0)
        ir_frame_every_s: float = Field(10.0, ge=0, description="periodic IR capture; 0 = only on request/alarm")
        ir_frames: list[str] = Field(default_factory=lambda: ["ir", "thermal", "camera_ir", "ir_optical"])
        hd_frames: list[str] = Field(default_factory=lambda: ["hd", "camera_hd", "rgb", "hd_optical"])
        capture_on_alarm: bool = True
        ir_hfov_deg: float = Field(57.0, gt=0, lt=180, description="thermal camera field of view (hot-spot placing)")
        ir_vfov_deg: float = Field(44.0, gt=0, lt=180)
        ir_mount: str = Field("ir", description="robot.sensors entry of the thermal camera")
        trench_half_width: float | None = Field(0.6, gt=0, description="wall model when no scan point matches")
        locate_hot_spots: bool = Field(True, description="place IR hot spots where they are, not at the robot")
        locate_min_delta_k: float = Field(5.0, ge=0, description="place only spots this much above ambient")
        depth_max_age_s: float = Field(0.6, ge=0, description="use a depth frame this recent to place hot spots")
        ir_alarm_range_m: float = Field(2.5, gt=0, description="alarm on a placed hot spot only within this range")
        ir_min_fixes: int = Field(2, ge=1, description="fixes within range before a hot spot is placed")
        ir_fix_window_s: float = Field(3.0, gt=0, description="a hot spot's place: median of the fixes this recent")
        ir_peak_hold_s: float = Field(2.0, ge=0, description="IR maximum = peak over this window (far spots flicker)")
        report: bool = Field(True, description="write OUTPUT_DIR/report.html at the end of the run")
        announce: bool = Field(True, description="print where the record, report and recording are at the end")

    config: Config

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self) -> None:
        self.rules = build_rules(self.config.alarms, where=f"{self.instance_id}.params.alarms")
        from pydantic import ValidationError
        from trenchbot.core.errors import ConfigError
        from trenchbot.core.plugin import format_validation_error

        try:
            self.grading = GradingConfig.model_validate(self.config.grading)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, prefix=f"{self.instance_id}.params.grading")) from None
        self.engine = AlarmEngine(self.rules)
        self._lock = threading.RLock()
        self.events: list[AlarmEvent] = []
        self._pending: collections.deque[AlarmEvent] = collections.deque()
        self._listeners: list[Listener] = []
        self.readings: list[Reading] = []
        self.latest: dict[str, tuple[float, float]] = {}  # quantity -> (t, value)
        self.writer: RecordWriter | None = None
        self.route: Route | None = None
        self.slam: Slam | None = None
        self.mission_state = "idle"
        self._pose: Pose2D | None = None
        self._odom_origin: Pose2D | None = None
        self._last_pose_t = -math.inf
        self._last_map_t = -math.inf
        self._last_ir_t = -math.inf
        self._capture: dict[str, str] = {}  # kind -> label of a requested capture
        self._latest_frames: dict[str, Image | DepthImage] = {}
        self.frames_saved = 0
        self.info: RunInfo | None = None
        self.output_dir: Path | None = None
        self._t = 0.0
        self._scan: LaserScan | None = None
        self.report_path: Path | None = None
        self.hot_spot_fixes = 0
        self._ir_window: collections.deque[tuple[float, float]] = collections.deque()
        self._fixes: collections.deque[tuple[float, float, float, float]] = collections.deque()

    def on_close(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            writer.close()
            self.writer = None

    # ------------------------------------------------------------------ wiring

    def subscribe(self, listener: Listener) -> None:
        """``listener(kind, fields)`` for every record line (``reading``, ``alarm``, ``state``, ``frame``...)."""
        self._listeners.append(listener)

    def _emit(self, line_type: str, t: float, **fields: Any) -> None:
        if self.writer is not None:
            self.writer.write(line_type, t, **fields)
        for listener in list(self._listeners):
            try:
                listener(line_type, {"t": t, **fields})
            except Exception as exc:  # a broken view must not stop the monitor
                self.context.log.warning("inspection listener %r failed: %s; removed", listener, exc)
                self._listeners.remove(listener)

    def _resolve_route(self) -> Route:
        mission = self.context.instances.get(self.config.mission or "")
        route = getattr(mission, "route", None)
        if isinstance(route, Route):
            return route
        if self.config.route_file:
            return Route.from_file(self.config.route_file)
        if self.config.route:
            return Route(np.asarray(self.config.route, dtype=float))
        return Route.straight(1000.0)

    def on_run_start(self, info: RunInfo) -> None:
        self.info = info
        self.output_dir = Path(info.output_dir) if info.output_dir else None
        self.route = self._resolve_route()
        self.slam = next((p for p in self.context.instances.values() if isinstance(p, Slam)), None)
        folder = Path(self.config.record_dir) if self.config.record_dir else (
            self.output_dir / RECORD_DIR if self.output_dir else None
        )
        if folder is not None:
            self.writer = RecordWriter(folder, fsync_every_s=self.config.fsync_every_s)
        t = self.context.clock.now()
        self._emit(
            "meta",
            t,
            profile=info.profile_name,
            seed=info.seed,
            simulated=info.simulated,
            route=self.route.points.tolist(),
            route_start_chainage=self.route.start_chainage,
            rules={name: rule.model_dump(mode="json") for name, rule in self.rules.items()},
            grading=self.grading.model_dump(mode="json"),
            robot={"length": self.context.robot.length, "width": self.context.robot.width},
            pid=os.getpid(),
        )

    # ------------------------------------------------------------------ mission API (thread-safe)

    def take_events(self) -> list[AlarmEvent]:
        """Alarm changes since the last call (the mission acts on these)."""
        with self._lock:
            out = list(self._pending)
            self._pending.clear()
        return out

    def active_alarms(self) -> dict[str, tuple[str, str]]:
        with self._lock:
            return {k: (lv.value, act.value) for k, (lv, act) in self.engine.active().items()}

    def log_state(self, t: float, old: str, new: str, reason: str, chainage_m: float | None = None) -> None:
        with self._lock:
            self.mission_state = new
            self._emit("state", t, **{"from": old, "to": new, "reason": reason, "chainage_m": chainage_m})

    def log_checkpoint(self, t: float, name: str, event: str, chainage_m: float, **fields: Any) -> None:
        with self._lock:
            self._emit("checkpoint", t, name=name, event=event, chainage_m=chainage_m, **fields)

    def request_capture(self, kinds: list[str], label: str) -> None:
        """Save the next frame of each kind (``ir``, ``hd``, ``depth``) with ``label``."""
        with self._lock:
            for kind in kinds:
                self._capture[kind] = label
                frame = self._latest_frames.get(kind)
                if frame is not None and self._t - _stamp(frame) < 0.5:
                    self._save_frame(kind, frame, label)
                    self._capture.pop(kind, None)

    # ------------------------------------------------------------------ messages

    def position(self) -> Pose2D | None:
        if self.slam is not None:
            est = self.slam.pose()
            if est is not None:
                return est.pose
        return self._pose

    def _place(self) -> tuple[float | None, float | None, float | None]:
        pose = self.position()
        if pose is None or self.route is None:
            return None, None, None
        return pose.x, pose.y, self.route.chainage(pose.x, pose.y)

    def on_message(self, source: str, message: Message) -> None:
        with self._lock:
            self._on_message(source, message)

    def _on_message(self, source: str, message: Message) -> None:
        if isinstance(message, WheelOdometry):
            if self._odom_origin is None:
                self._odom_origin = message.pose
            self._pose = self._odom_origin.between(message.pose)
            self._tick(message.header.stamp)
        elif isinstance(message, PoseStamped) and message.header.frame_id == "map":
            self._pose = message.pose
        elif isinstance(message, LaserScan):
            if message.header.frame_id in ("laser", "base_link"):
                self._scan = message
        elif isinstance(message, FusedScan):
            self._scan = message.scan
        elif isinstance(message, GasReading):
            quantity = GAS_QUANTITY[message.species]
            value = _to_standard_unit(message)
            if value is not None:
                self._reading(quantity, value, message.header.stamp, source)
        elif isinstance(message, TemperatureReading):
            self._reading(Quantity.TEMPERATURE, message.celsius, message.header.stamp, source)
        elif isinstance(message, HumidityReading):
            self._reading(Quantity.HUMIDITY, message.relative_percent, message.header.stamp, source)
        elif isinstance(message, WaterLevelReading):
            self._reading(Quantity.WATER_DEPTH, message.depth_m, message.header.stamp, source)
        elif isinstance(message, Image):
            self._image(message, source)
        elif isinstance(message, DepthImage):
            self._latest_frames["depth"] = message
            self._maybe_capture("depth", message)
        elif isinstance(message, SensorWait):  # the runtime's stale-input guard: record and show it
            self._emit("sensors", message.header.stamp, waiting=message.waiting, inputs=list(message.inputs),
                       ages_s=list(message.ages_s), reason=message.reason, state=self.mission_state)

    def _tick(self, t: float) -> None:
        self._t = max(self._t, t)
        if t - self._last_pose_t >= self.config.pose_every_s:
            self._last_pose_t = t
            pose = self.position()
            if pose is not None and self.route is not None:
                self._emit(
                    "pose", t, x=pose.x, y=pose.y, yaw=pose.yaw, chainage_m=self.route.chainage(pose.x, pose.y),
                    state=self.mission_state,
                )
        if self.writer is not None and self.slam is not None and t - self._last_map_t >= self.config.map_every_s:
            self._last_map_t = t
            self._snapshot_map()

    def _snapshot_map(self) -> None:
        if self.writer is None or self.slam is None:
            return
        try:
            grid = self.slam.map()
        except Exception:
            return
        if grid.data.size:
            self.writer.save_map(grid)

    def _reading(
        self, quantity: Quantity, value: float, t: float, source: str, at: tuple[float, float] | None = None,
        alarm: bool = True, **extra: Any,
    ) -> None:
        """One reading, placed at the robot (or at ``at``, map x, y, for a located hot spot)."""
        self._tick(t)
        x, y, ch = self._place()
        if at is not None and self.route is not None:
            extra.update(robot_chainage_m=ch)
            x, y, ch = at[0], at[1], self.route.chainage(*at)
        self.latest[quantity.value] = (t, value)
        if not alarm:
            extra["graded"] = False  # neither alarmed on nor graded (a hot spot not placed near enough)
        fields = {"quantity": quantity.value, "value": value, "chainage_m": ch, **extra}
        graded = graded_reading(fields)  # the report grades the record through the same test
        if graded is not None:
            self.readings.append(graded)
        self._emit(
            "reading", t, quantity=quantity.value, value=value, x=x, y=y, chainage_m=ch, source=source,
            state=self.mission_state, **extra,
        )
        if not alarm:
            return
        for event in self.engine.update(quantity, value, t, chainage_m=ch, x=x, y=y):
            self.events.append(event)
            self._pending.append(event)
            self._emit("alarm", t, **event.as_dict(), message=event.message())
            if event.change == "raised" and self.config.capture_on_alarm:
                label = f"{event.rule} {event.level}"
                self._capture.setdefault("ir", label)
                self._capture.setdefault("hd", label)

    def _image(self, image: Image, source: str) -> None:
        kind = self._image_kind(image)
        if kind is None:
            return
        t = image.header.stamp
        self._latest_frames[kind] = image
        if kind == "ir":
            try:
                celsius = thermal_celsius(image)
            except ValueError:
                return
            finite = celsius[np.isfinite(celsius)]
            if finite.size == 0:
                return
            frame_max = float(finite.max())
            self._ir_window.append((t, frame_max))
            while self._ir_window and self._ir_window[0][0] < t - self.config.ir_peak_hold_s - 1e-9:
                self._ir_window.popleft()
            t_max = max(v for _, v in self._ir_window)
            air = self.latest.get(Quantity.TEMPERATURE.value)
            ambient = air[1] if air is not None and t - air[0] < 30.0 else float(np.median(finite))
            self._reading(Quantity.IR_MAX, t_max, t, source)
            locate = self.config.locate_hot_spots and frame_max - ambient >= self.config.locate_min_delta_k
            fix = self._locate(celsius) if locate else None
            at, extra, alarm = None, {}, not locate  # a hot spot alarms once it is placed near enough
            if fix is not None:
                (fx, fy), how, rng = fix
                self._fixes.append((t, fx, fy, rng))
                while self._fixes and self._fixes[0][0] < t - self.config.ir_fix_window_s - 1e-9:
                    self._fixes.popleft()
                near = [(x, y) for _, x, y, r in self._fixes if r <= self.config.ir_alarm_range_m]
                if len(near) >= self.config.ir_min_fixes:  # the median of recent near fixes: far ones are metres off
                    at = (float(np.median([p[0] for p in near])), float(np.median([p[1] for p in near])))
                    extra = {"located": how, "range_m": round(rng, 3), "fixes": len(near)}
                    alarm = True
                else:
                    extra = {"located": how, "range_m": round(rng, 3), "far": True}
                    alarm = False  # seen too far away to place: wait until it is nearer
            self._reading(Quantity.IR_HOTSPOT, t_max - ambient, t, source, at=at, alarm=alarm, **extra)
            if self.config.ir_frame_every_s > 0 and t - self._last_ir_t >= self.config.ir_frame_every_s:
                self._capture.setdefault("ir", "periodic")
        self._maybe_capture(kind, image)

    def _locate(self, celsius: np.ndarray) -> tuple[tuple[float, float], str, float] | None:
        """Map position of the hottest pixel (see :mod:`hotspot`), the method and its range, or None."""
        pose = self.position()
        if pose is None:
            return None
        filled = np.where(np.isfinite(celsius), celsius, -np.inf)
        row, col = np.unravel_index(int(np.argmax(filled)), filled.shape)
        h, w = celsius.shape
        k = CameraIntrinsics.from_fov(w, h, self.config.ir_hfov_deg, self.config.ir_vfov_deg)
        robot = self.context.robot
        try:
            camera = robot.mount(self.config.ir_mount).transform()
            lidar = robot.mount("lidar").transform()
        except Exception:
            return None
        fix = None
        depth = self._latest_frames.get("depth")
        if isinstance(depth, DepthImage) and abs(depth.header.stamp - self._t) <= self.config.depth_max_age_s:
            try:
                fix = locate_with_depth(float(row), float(col), k, camera, depth, robot.mount("depth").transform())
            except Exception:
                fix = None
        if fix is None:
            fix = locate_hot_spot(float(row), float(col), k, camera, scan=self._scan, lidar=lidar,
                                  half_width=self.config.trench_half_width)
        if fix is None:
            return None
        self.hot_spot_fixes += 1
        p = pose.compose(Pose2D(fix.x, fix.y, 0.0))
        return (p.x, p.y), fix.method, math.hypot(fix.x - camera.x, fix.y - camera.y)

    def _image_kind(self, image: Image) -> str | None:
        frame = image.header.frame_id
        if frame in self.config.ir_frames:
            return "ir"
        if frame in self.config.hd_frames:
            return "hd"
        if image.encoding in THERMAL_ENCODINGS:
            return "ir"
        if image.encoding in COLOUR_ENCODINGS:
            return "hd"
        return None

    def _maybe_capture(self, kind: str, frame: Image | DepthImage) -> None:
        label = self._capture.pop(kind, None)
        if label is not None:
            self._save_frame(kind, frame, label)

    def _save_frame(self, kind: str, frame: Image | DepthImage, label: str) -> None:
        t = _stamp(frame)
        x, y, ch = self._place()
        extra: dict[str, Any] = {"x": x, "y": y, "chainage_m": ch}
        if kind == "ir" and isinstance(frame, Image):
            celsius = thermal_celsius(frame)
            rgb = colourise(celsius)
            extra["max_c"] = float(np.nanmax(celsius))
            self._last_ir_t = t
        elif kind == "depth" and isinstance(frame, DepthImage):
            d = np.where(frame.depth > 0, frame.depth, np.nan)
            rgb = colourise(d, frame.range_min, frame.range_max, cmap="viridis")
        elif isinstance(frame, Image):
            rgb = colour_rgb(frame)
        else:
            return
        self.frames_saved += 1
        if self.writer is not None:
            self.writer.save_frame(t, kind, rgb, label=label, **extra)
        else:
            self._emit("frame", t, kind=kind, file=None, label=label, **extra)

    # ------------------------------------------------------------------ end of run

    def grades(self) -> list[dict[str, Any]]:
        alarm_ch = [e.chainage_m for e in self.events if e.change == "raised" and e.chainage_m is not None]
        return compute_grades(self.readings, rules=self.rules, config=self.grading, alarm_chainages=alarm_ch)

    def summary_fields(self) -> dict[str, Any]:
        """``alarms`` and ``grades`` for summary.json."""
        with self._lock:
            return {"alarms": summary_alarms(self.events), "grades": self.grades()}

    def report(self) -> dict[str, Any]:
        """summary.json: ``alarms`` (every raise), ``grades`` (one per segment), where the record and report are."""
        out = self.summary_fields()
        if self.output_dir is not None:
            out["inspection"] = {
                "record": str(self.output_dir / RECORD_DIR),
                "report": str(self.output_dir / "report.html") if self.config.report else None,
            }
        return out

    def on_run_end(self, summary: dict[str, Any]) -> None:
        mission = self.context.instances.get(self.config.mission or "")
        end_of_run = getattr(mission, "end_of_run", None)
        if callable(end_of_run):
            end_of_run()
        with self._lock:
            self._snapshot_map()
            fields = self.summary_fields()
            self._emit(
                "end", self.context.clock.now(), summary=_jsonable(summary), mission_state=self.mission_state,
                **fields,
            )
            if self.writer is not None:
                self.writer.close()
                self.writer = None
        if self.output_dir is not None and self.config.report and (self.output_dir / RECORD_DIR).is_dir():
            from trenchbot.plugins.inspection.report import write_report

            try:
                self.report_path = write_report(self.output_dir)
            except Exception as exc:
                self.context.log.warning("inspection report failed: %s", exc)
        if self.config.announce and self.output_dir is not None:
            recording = self.output_dir / RECORD_DIR / "operator.rrd"
            lines = [f"inspection record: {self.output_dir / RECORD_DIR}"]
            if self.report_path is not None:
                lines.append(f"inspection report: {self.report_path}")
            if recording.is_file():
                lines.append(f"operator recording: {recording} (open with: rerun {recording})")
            sys.stderr.write("\n".join(lines) + "\n")


def _jsonable(obj: Any) -> Any:
    return json.loads(jsonout.dumps(obj, default=str))


def _stamp(frame: Image | DepthImage) -> float:
    return float(frame.header.stamp)


def _to_standard_unit(message: GasReading) -> float | None:
    """The reading in the unit of GAS_UNITS (CH4 %vol -> %LEL: 1 %vol = 20 %LEL, LEL 5 %vol)."""
    want = GAS_UNITS[message.species]
    unit = message.unit.strip()
    if unit == want:
        return float(message.value)
    if message.species is GasSpecies.CH4 and unit in ("%vol", "%VOL", "vol%"):
        return float(message.value) * 20.0
    if message.species is GasSpecies.CH4 and unit == "ppm":
        return float(message.value) / 500.0  # 10 000 ppm = 1 %vol = 20 %LEL
    if message.species in (GasSpecies.CO, GasSpecies.H2S) and unit == "ppb":
        return float(message.value) / 1000.0
    return None


PLUGINS = [InspectionMonitor]
