"""The operator view: a live rerun view laid out like the paper's Figure 16 (the upper computer).

Figure 16 shows the IR, depth and HD video, the live gas concentrations and the wading (water)
information in the middle, the built map upper right and the maximum temperature lower right.
This view keeps that layout (rerun blueprint, three columns):

- left: ``camera/ir`` (false colour, deg C range in the status), ``camera/depth``, ``camera/hd``;
- middle: ``plots/gas/<o2|ch4|co|h2s>`` and ``plots/water`` with their alarm thresholds as
  constant series, and the alarm log ``alarms``;
- right: ``map`` (occupied map cells, route, robot and trajectory, anomalies coloured by level;
  drawn with y up), ``plots/temperature`` (IR maximum and air temperature with thresholds),
  and ``status`` (mission state, chainage, active alarms, maximum temperature, wading state).

It reads the alarm engine's output from the ``inspection-monitor`` (instance ``monitor``) and the
images from the bus. By default it writes ``OUTPUT_DIR/inspection/operator.rrd`` and serves the
view on 127.0.0.1 only (gRPC ``grpc_port``; the web viewer on ``web_port``, the rerun CLI as a child
process, no browser opened); ``bind`` another address (with a warning: no authentication) to
serve the network; ``serve: false`` for a file only, ``sink: memory`` in tests.

Size budget (the default): chunks batched over ``batch_s``, images at most ``image_rate_hz`` per camera, depth and IR at
1/``image_scale`` of the resolution (depth in mm as uint16, IR and HD as JPEG of ``jpeg_quality`` from 64 x 64 pixels),
the map only when its occupied cells changed (checked every ``map_every_s``). ``full_rate: true``
records every image at full resolution, lossless (depth float32 metres), and the map every
``map_every_s``. The recording is flushed every ``flush_every_s`` of wall time, so a killed run
loses at most that much; ``trenchbot report DIR`` repairs the footer it leaves out.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator
from trenchbot.core.errors import PluginError
from trenchbot.core.kinds import Observer, RunInfo
from trenchbot.core.messages import DepthImage, Image, Message, Pose2D, stamp_of
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.inspection.monitor import (
    InspectionMonitor,
    colour_rgb,
    colourise,
    thermal_celsius,
)
from trenchbot.plugins.inspection.record import RECORD_DIR
from trenchbot.plugins.observers.rerun_serving import (
    Flusher,
    LiveServer,
    normalise_bind,
    serve_or_record_only,
)

LEVEL_RGB = {"notice": (212, 160, 23), "warning": (224, 112, 0), "danger": (200, 0, 0)}
JPEG_MIN_PIXELS = 64 * 64  # smaller images stay raw: a JPEG's headers outweigh them
GAS_PLOTS = {"o2": "O2 (%vol)", "ch4": "CH4 (%LEL)", "co": "CO (ppm)", "h2s": "H2S (ppm)"}


def _flip(xy: np.ndarray) -> np.ndarray:
    """Map (x, y-up) to rerun's 2D view (y down)."""
    out = np.asarray(xy, dtype=np.float64).reshape(-1, 2).copy()
    out[:, 1] *= -1.0
    return out


def figure16_blueprint() -> Any:
    import rerun.blueprint as rrb

    left = rrb.Vertical(
        rrb.Spatial2DView(origin="camera/ir", name="Infrared"),
        rrb.Spatial2DView(origin="camera/depth", name="Depth"),
        rrb.Spatial2DView(origin="camera/hd", name="HD camera"),
    )
    middle = rrb.Vertical(
        rrb.Grid(*[rrb.TimeSeriesView(origin=f"plots/gas/{q}", name=title) for q, title in GAS_PLOTS.items()]),
        rrb.TimeSeriesView(origin="plots/water", name="Wading: water depth (m)"),
        rrb.TextLogView(origin="alarms", name="Alarm log"),
        row_shares=[3, 1.2, 1.5],
    )
    right = rrb.Vertical(
        rrb.Spatial2DView(origin="map", name="Map"),
        rrb.TimeSeriesView(origin="plots/temperature", name="Temperature (IR maximum, air)"),
        rrb.TextDocumentView(origin="status", name="Status"),
        row_shares=[2, 1.2, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, middle, right, column_shares=[1, 1.3, 1.5]), collapse_panels=True)


class OperatorView(Observer):
    """Live rerun operator view laid out like the paper's Figure 16 (map, gas, water, temperature, video, alarms)."""

    name: ClassVar[str] = "operator-view"

    class Config(PluginConfig):
        monitor: str = Field("monitor", description="instance id of the inspection-monitor")
        sink: Literal["file", "memory", "none"] = Field("file", description="file: OUTPUT_DIR/inspection/operator.rrd")
        path: str | None = Field(None, description="recording file (default OUTPUT_DIR/inspection/operator.rrd)")
        serve: bool = Field(True, description="serve the live view (gRPC, and the web viewer) on `bind`")
        bind: str = Field("127.0.0.1", description="address the live view listens on; anything but a loopback "
                          "address (0.0.0.0: every interface) prints a warning: the stream has no authentication")
        grpc_port: int = Field(9877, ge=1, le=65535)
        web_viewer: bool = Field(True, description="also serve the browser viewer on bind:web_port")
        web_port: int = Field(9091, ge=1, le=65535)
        full_rate: bool = Field(False, description="every image at full resolution, lossless; the map every "
                                "map_every_s (no size budget)")
        image_rate_hz: float = Field(1.0, gt=0, description="most images per second per camera (budget)")
        image_scale: int = Field(2, ge=1, le=16, description="depth / IR / HD images at 1/n of the resolution (budget)")
        jpeg_quality: int = Field(80, ge=1, le=100, description="IR and HD images as JPEG of this quality (budget)")
        map_every_s: float = Field(5.0, gt=0, description="check the SLAM map this often (budget: log it if changed)")
        status_every_s: float = Field(1.0, gt=0)
        flush_every_s: float = Field(2.0, ge=0, description="flush the recording this often (wall s; 0: at the end)")
        batch_s: float = Field(1.0, gt=0, description="rerun's chunk batching period (wall s): longer, fewer and "
                               "larger chunks (each chunk carries about 1 kB of schema)")

        @field_validator("bind")
        @classmethod
        def _bind(cls, value: str) -> str:
            return normalise_bind(value)

    config: Config

    @classmethod
    def contract_setup(cls, context: Any) -> dict[str, Any]:
        """Contract tests: a monitor peer, no server, no file."""
        context.instances["monitor"] = InspectionMonitor({}, context=context, instance_id="monitor")
        return {"serve": False, "sink": "none"}

    def on_configure(self) -> None:
        try:
            import rerun as rr
        except ImportError as exc:
            raise PluginError("operator-view needs rerun-sdk: pip install 'rerun-sdk>=0.41,<0.42'") from exc
        self.rr = rr
        self.rec: Any = None
        self.file: Path | None = None
        self.url: str | None = None
        self.web_url: str | None = None
        self.live: LiveServer | None = None
        self.flusher = Flusher(self.config.flush_every_s)
        self._map_key: tuple[int, int] | None = None
        self.monitor: InspectionMonitor | None = None
        self._lock = threading.RLock()
        self._last_image: dict[str, float] = {}
        self._last_map = -math.inf
        self._last_status = -math.inf
        self._track: list[tuple[float, float]] = []
        self._anomalies: list[tuple[float, float, str, str]] = []
        self._max_ir = -math.inf
        self._latest: dict[str, float] = {}
        self._state = "idle"
        self._chainage: float | None = None
        self.logged = 0
        self.images_logged = 0
        self.maps_logged = 0

    # ------------------------------------------------------------------ start / stop

    def on_run_start(self, info: RunInfo) -> None:
        rr = self.rr
        self.monitor = self.context.instance(self.config.monitor, InspectionMonitor)
        self.rec = rr.RecordingStream("trenchbot-operator", recording_id=f"{info.profile_name}-{info.seed}",
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=self.config.batch_s))
        sinks: list[Any] = []
        if self.config.sink == "file":
            if self.config.path:
                self.file = Path(self.config.path)
            elif info.output_dir:
                self.file = Path(info.output_dir) / RECORD_DIR / "operator.rrd"
            if self.file is not None:
                self.file.parent.mkdir(parents=True, exist_ok=True)
                sinks.append(rr.FileSink(str(self.file)))
        elif self.config.sink == "memory":
            self.memory = self.rec.memory_recording()
        if self.config.serve:
            c = self.config
            self.live = serve_or_record_only(rr, who="operator view", bind=c.bind, grpc_port=c.grpc_port,
                                             web_port=c.web_port if c.web_viewer else None, log=self.context.log)
            if self.live is not None:
                sinks.append(self.live.sink)
                self.url, self.web_url = self.live.url, self.live.web_url
        if sinks:
            self.rec.set_sinks(*sinks)
        self.rec.send_blueprint(figure16_blueprint())
        self._static()
        self.monitor.subscribe(self._on_line)

    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        assert self.monitor is not None
        rules = self.monitor.rules
        colours = {"o2": (30, 144, 255), "ch4": (220, 20, 60), "co": (128, 128, 128), "h2s": (218, 165, 32)}
        for q in GAS_PLOTS:
            rec.log(f"plots/gas/{q}/value", rr.SeriesLines(names=q.upper(), colors=colours[q], widths=2), static=True)
        rec.log("plots/water/value", rr.SeriesLines(names="water depth", colors=(30, 144, 255), widths=2), static=True)
        rec.log("plots/temperature/ir_max", rr.SeriesLines(names="IR max", colors=(255, 69, 0), widths=2), static=True)
        rec.log("plots/temperature/air", rr.SeriesLines(names="air", colors=(46, 139, 87), widths=2), static=True)
        for name, rule in rules.items():
            for t in rule.thresholds:
                path = self._threshold_path(rule.quantity.value, name, t.level.value)
                if path:
                    rec.log(path, rr.SeriesLines(names=f"{name} {t.level.value} {t.value:g}",
                                                 colors=LEVEL_RGB[t.level.value], widths=1), static=True)
        if self.monitor.route is not None:
            rec.log("map/route", rr.LineStrips2D([_flip(self._route_points())], colors=(150, 150, 150), radii=0.01),
                    static=True)
        rec.log("status", rr.TextDocument("mission starting", media_type=rr.MediaType.MARKDOWN))

    def _route_points(self) -> np.ndarray:
        assert self.monitor is not None
        route = self.monitor.route
        assert route is not None
        mission = self.context.instances.get(self.monitor.config.mission or "")
        end = route.end_chainage if mission is not None and getattr(mission, "route", None) is route else None
        if end is None:
            end = route.start_chainage + min(route.length, 100.0)
        return np.asarray(route.between(route.start_chainage, end, step=0.5))

    @staticmethod
    def _threshold_path(quantity: str, rule: str, level: str) -> str | None:
        if quantity in GAS_PLOTS:
            return f"plots/gas/{quantity}/{rule}_{level}"
        if quantity == "water_depth":
            return f"plots/water/{rule}_{level}"
        if quantity == "temperature":
            return f"plots/temperature/{rule}_{level}"
        return None

    def on_run_end(self, summary: dict[str, Any]) -> None:
        with self._lock:
            if self.rec is None:
                return
            self.rec.set_time("time", duration=float(summary.get("sim_time_s", 0.0)))
            self._log_status(force=True, final=str(summary.get("status", "")))
            self.rec.flush()

    def on_close(self) -> None:
        rec = getattr(self, "rec", None)
        if rec is not None:
            rec.flush()
            self.rec = None
        live = getattr(self, "live", None)
        if live is not None and live.web is not None:
            live.web.close()

    def report(self) -> dict[str, Any]:
        return {"operator_view": {"recording": str(self.file) if self.file else None, "url": self.url,
                                  "web_viewer": self.web_url}}

    # ------------------------------------------------------------------ the monitor's lines

    def _on_line(self, kind: str, fields: dict[str, Any]) -> None:
        with self._lock:
            if self.rec is None:
                return
            rr, rec = self.rr, self.rec
            t = float(fields.get("t", 0.0))
            rec.set_time("time", duration=t)
            if kind == "reading":
                self._reading(fields)
            elif kind == "alarm":
                level = {"notice": rr.TextLogLevel.INFO, "warning": rr.TextLogLevel.WARN,
                         "danger": rr.TextLogLevel.ERROR}.get(fields.get("level") or "", rr.TextLogLevel.INFO)
                rec.log("alarms", rr.TextLog(str(fields.get("message", fields.get("rule"))), level=level))
                if fields.get("change") == "raised" and fields.get("x") is not None:
                    self._anomalies.append((fields["x"], fields["y"], f"{fields['rule']} {fields['level']}",
                                            fields["level"]))
                    xy = _flip(np.array([[a[0], a[1]] for a in self._anomalies]))
                    rec.log("map/anomalies", rr.Points2D(xy, radii=0.12, labels=[a[2] for a in self._anomalies],
                                                         colors=[LEVEL_RGB.get(a[3], (80, 80, 80))
                                                                 for a in self._anomalies]))
                self._log_status(force=True)
            elif kind == "state":
                self._state = str(fields.get("to"))
                if "blocked by an overhead obstacle" in str(fields.get("reason")):
                    self._blocked = str(fields.get("reason"))
                rec.log("alarms", rr.TextLog(f"mission {fields.get('from')} -> {fields.get('to')}: "
                                             f"{fields.get('reason')}", level=rr.TextLogLevel.DEBUG))
                self._log_status(force=True)
            elif kind == "pose":
                self._pose(t, Pose2D(fields["x"], fields["y"], fields["yaw"]), fields.get("chainage_m"))
            elif kind == "sensors":  # the runtime's stale-input guard
                self._sensors = str(fields.get("reason")) if fields.get("waiting") else None
                rec.log("alarms", rr.TextLog(str(fields.get("reason")), level=rr.TextLogLevel.WARN
                                             if fields.get("waiting") else rr.TextLogLevel.INFO))
                self._log_status(force=True)
            self.logged += 1
            self.flusher.maybe(rec)

    def _reading(self, fields: dict[str, Any]) -> None:
        rr, rec = self.rr, self.rec
        q, value = fields["quantity"], fields.get("value")
        if value is None:
            return
        self._latest[q] = value
        assert self.monitor is not None
        if q in GAS_PLOTS:
            rec.log(f"plots/gas/{q}/value", rr.Scalars(value))
        elif q == "water_depth":
            rec.log("plots/water/value", rr.Scalars(value))
        elif q == "temperature":
            rec.log("plots/temperature/air", rr.Scalars(value))
        elif q == "ir_max":
            self._max_ir = max(self._max_ir, value)
            rec.log("plots/temperature/ir_max", rr.Scalars(value))
        for name, rule in self.monitor.engine.rules_for(_quantity(q)):
            for th in rule.thresholds:
                path = self._threshold_path(q, name, th.level.value)
                if path:
                    rec.log(path, rr.Scalars(th.value))
        if self._chainage is not None:
            self._log_status()

    def _pose(self, t: float, pose: Pose2D, chainage: float | None) -> None:
        rr, rec = self.rr, self.rec
        self._chainage = chainage
        self._track.append((pose.x, pose.y))
        xy = _flip(np.array([[pose.x, pose.y]]))
        rec.log("map/robot", rr.Points2D(xy, radii=0.15, colors=(0, 120, 255)))
        rec.log("map/robot/heading", rr.Arrows2D(origins=xy, vectors=[[0.4 * math.cos(pose.yaw),
                                                                       -0.4 * math.sin(pose.yaw)]]))
        if len(self._track) % 4 == 1:
            rec.log("map/trajectory", rr.LineStrips2D([_flip(np.array(self._track))], colors=(0, 120, 255)))
        if t - self._last_map >= self.config.map_every_s:
            self._last_map = t
            self._log_map()
        self._log_status()

    def _log_map(self) -> None:
        slam = self.monitor.slam if self.monitor is not None else None
        if slam is None:
            return
        try:
            grid = slam.map()
        except Exception:
            return
        rows, cols = np.nonzero(grid.occupied_mask())
        if rows.size == 0:
            return
        if not self.config.full_rate:  # the budget: only a map whose occupied cells changed
            key = (int(rows.size), hash((rows.tobytes(), cols.tobytes(), grid.width, grid.height)))
            if key == self._map_key:
                return
            self._map_key = key
        pts = grid.cell_centres(rows, cols)
        self.maps_logged += 1
        self.rec.log("map/occupied", self.rr.Points2D(_flip(pts), radii=grid.resolution / 2, colors=(40, 40, 40)))

    def _log_status(self, *, force: bool = False, final: str = "") -> None:
        t = self._latest_time()
        if not force and t - self._last_status < self.config.status_every_s:
            return
        self._last_status = t
        assert self.monitor is not None
        active = self.monitor.active_alarms()
        water = self._latest.get("water_depth")
        wading = "-"
        if water is not None:
            wade = self.monitor.rules.get("water_depth")
            limit = wade.thresholds[-1].value if wade and wade.thresholds else math.inf
            wading = f"{water * 1000:.0f} mm ({'over the wading limit' if water >= limit else 'passable'})"
        lines = [
            f"### Mission: **{self._state}**{'  (run ' + final + ')' if final else ''}",
            f"- chainage: {self._chainage:.1f} m" if self._chainage is not None else "- chainage: -",
            f"- maximum temperature (IR): {self._max_ir:.1f} degC" if math.isfinite(self._max_ir)
            else "- maximum temperature (IR): -",
            f"- wading: {wading}",
            "- gases: " + ", ".join(f"{q.upper()} {self._latest[q]:.3g}" for q in GAS_PLOTS if q in self._latest),
            f"- **{self._sensors}**" if getattr(self, "_sensors", None) else "- sensors: fresh",
            f"- **{self._blocked}**" if getattr(self, "_blocked", None) else "- path: no overhead obstacle",
            "- active alarms: " + (", ".join(f"{k} ({lv}, {act})" for k, (lv, act) in sorted(active.items()))
                                   or "none"),
        ]
        self.rec.log("status", self.rr.TextDocument("\n".join(lines), media_type=self.rr.MediaType.MARKDOWN))

    def _latest_time(self) -> float:
        return self.monitor._t if self.monitor is not None else 0.0

    # ------------------------------------------------------------------ images from the bus

    def on_message(self, source: str, message: Message) -> None:
        if not isinstance(message, Image | DepthImage):
            return
        with self._lock:
            if self.rec is None or self.monitor is None:
                return
            t = stamp_of(message)
            kind = "depth" if isinstance(message, DepthImage) else self.monitor._image_kind(message)
            if kind is None:
                return
            full = self.config.full_rate
            if not full and t - self._last_image.get(kind, -math.inf) < 1.0 / self.config.image_rate_hz - 1e-6:
                return
            self._last_image[kind] = t
            rr, rec = self.rr, self.rec
            rec.set_time("time", duration=t)
            n = 1 if full else self.config.image_scale
            if isinstance(message, DepthImage):
                depth = np.nan_to_num(np.asarray(message.depth)[::n, ::n], nan=0.0, posinf=0.0, neginf=0.0)
                if full:
                    rec.log("camera/depth", rr.DepthImage(depth.astype(np.float32), meter=1.0))
                else:  # millimetres: 0.001 m steps, half the bytes of float32
                    mm = np.clip(np.rint(depth * 1000.0), 0, 65535).astype(np.uint16)
                    rec.log("camera/depth", rr.DepthImage(mm, meter=1000.0))
            else:
                rgb = colourise(thermal_celsius(message)) if kind == "ir" else colour_rgb(message)
                rgb = np.ascontiguousarray(rgb[::n, ::n])
                image = rr.Image(rgb)
                if not full and rgb.shape[0] * rgb.shape[1] >= JPEG_MIN_PIXELS:
                    image = image.compress(jpeg_quality=self.config.jpeg_quality)
                rec.log(f"camera/{'ir' if kind == 'ir' else 'hd'}", image)
            self.logged += 1
            self.images_logged += 1
            self.flusher.maybe(rec)


def _quantity(name: str) -> Any:
    from trenchbot.plugins.inspection.alarms import Quantity

    return Quantity(name)


PLUGINS = [OperatorView]
