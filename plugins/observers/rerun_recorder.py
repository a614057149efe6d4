"""Records every message of a run to a rerun recording (``.rrd``), optionally served live.

Entity layout (one 2D map view, one robot-frame view, time series, images):

- ``map/pose/<source>``, ``map/trajectory/<source>``: SLAM and ground-truth poses in their frames;
- ``map/scan``: the latest scan drawn at the latest SLAM pose; ``map/path/<source>``: paths
  published by planners and fusion policies; ``map/obstacles/<source>``;
- ``robot/scan/<source>``: scans in the sensor frame; fused scans coloured by provenance
  (LIDAR blue, depth orange);
- ``camera/<source>``: depth and other images; ``series/...``: IMU, attitude, commands, environment.

The timeline ``time`` is the run clock (simulated or wall) in seconds.

``serve: true`` adds a gRPC server on ``bind`` (127.0.0.1 by default; any other address prints a
warning: no authentication) beside the file, and the web viewer on ``bind:web_port`` (the rerun
CLI as a child process; rerun's in-process web viewer ignores the bind address). Size budget (the
default): images at most ``image_rate_hz`` per source at 1/``image_scale`` of the resolution,
scans at most ``scan_rate_hz`` per source, occupancy grids only when changed; ``full_rate: true``
records every message as it came. The file is flushed every ``flush_every_s`` (wall) so that a
killed run loses at most that much; ``trenchbot report DIR`` repairs the missing footer.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, field_validator
from trenchbot.core.errors import PluginError
from trenchbot.core.kinds import Observer, RunInfo
from trenchbot.core.messages import (
    REGISTRATION_SUFFIX,
    AttitudeEstimate,
    DepthImage,
    FusedScan,
    GasReading,
    HumidityReading,
    Image,
    ImuSample,
    LaserScan,
    Message,
    ObstacleList,
    OccupancyGrid,
    PoseStamped,
    ScanSource,
    TemperatureReading,
    VelocityCommand,
    WaterLevelReading,
    WheelOdometry,
    stamp_of,
)
from trenchbot.core.messages import Path as PathMessage
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.observers.rerun_serving import (
    Flusher,
    LiveServer,
    normalise_bind,
    serve_or_record_only,
)

SOURCE_COLOURS = {
    ScanSource.NONE.value: (120, 120, 120),
    ScanSource.LIDAR.value: (30, 144, 255),
    ScanSource.DEPTH.value: (255, 140, 0),
}


class RerunRecorder(Observer):
    """Writes every message of a run to a rerun .rrd recording (and optionally serves it live)."""

    name: ClassVar[str] = "rerun-recorder"

    class Config(PluginConfig):
        path: str = Field("recording.rrd", description="file name, relative to the run's output folder")
        serve: bool = Field(False, description="also serve the live stream (gRPC, and the web viewer) on `bind`")
        bind: str = Field("127.0.0.1", description="address the live stream listens on; anything but a loopback "
                          "address (0.0.0.0: every interface) prints a warning: the stream has no authentication")
        grpc_port: int = Field(9876, ge=1, le=65535)
        web_viewer: bool = Field(True, description="with serve: also the browser viewer on bind:web_port")
        web_port: int = Field(9090, ge=1, le=65535)
        imu_every: int = Field(10, ge=1, description="record every n-th IMU sample")
        max_trajectory: int = Field(100_000, ge=10, description="poses kept per trajectory line")
        full_rate: bool = Field(False, description="every message as it came (no size budget)")
        image_rate_hz: float = Field(1.0, gt=0, description="most images per second per source (budget)")
        image_scale: int = Field(2, ge=1, le=16, description="images at 1/n of the resolution (budget)")
        scan_rate_hz: float = Field(5.0, gt=0, description="most scans per second per source (budget)")
        flush_every_s: float = Field(2.0, ge=0, description="flush the file this often (wall s; 0: at the end)")
        batch_s: float = Field(1.0, gt=0, description="rerun's chunk batching period (wall s)")

        @field_validator("bind")
        @classmethod
        def _bind(cls, value: str) -> str:
            return normalise_bind(value)

    config: Config

    def on_configure(self) -> None:
        try:
            import rerun as rr
        except ImportError as exc:
            raise PluginError(
                "rerun-recorder needs rerun-sdk: pip install 'trenchbot[rerun]'"
            ) from exc
        self.rr = rr
        self.rec: Any = None
        self.file: Path | None = None
        self._imu_count = 0
        self._trajectories: dict[str, list[tuple[float, float]]] = {}
        self._slam_pose: PoseStamped | None = None
        self._last: dict[str, float] = {}
        self._grids: dict[str, int] = {}
        self.url: str | None = None
        self.web_url: str | None = None
        self.live: LiveServer | None = None
        self.flusher = Flusher(self.config.flush_every_s)
        self.logged = 0

    def on_run_start(self, info: RunInfo) -> None:
        rr, c = self.rr, self.config
        self.rec = rr.RecordingStream("trenchbot", recording_id=f"{info.profile_name}-{info.seed}",
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=c.batch_s))
        folder = Path(info.output_dir) if info.output_dir else Path.cwd()
        folder.mkdir(parents=True, exist_ok=True)
        self.file = folder / c.path
        sinks: list[Any] = [rr.FileSink(str(self.file))]
        if c.serve:
            self.live = serve_or_record_only(rr, who="rerun recorder", bind=c.bind, grpc_port=c.grpc_port,
                                             web_port=c.web_port if c.web_viewer else None, log=self.context.log)
            if self.live is not None:
                sinks.append(self.live.sink)
                self.url, self.web_url = self.live.url, self.live.web_url
        self.rec.set_sinks(*sinks)
        self.rec.log("map", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def _due(self, key: str, t: float, rate_hz: float) -> bool:
        """Budget: whether ``key`` may log at ``t`` (at most ``rate_hz``); always with ``full_rate``."""
        if self.config.full_rate:
            return True
        if t - self._last.get(key, -math.inf) < 1.0 / rate_hz - 1e-6:  # stamps a period apart, within rounding
            return False
        self._last[key] = t
        return True

    def on_message(self, source: str, message: Message) -> None:
        if self.rec is None:
            return
        t = stamp_of(message)
        if not self._wanted(source, message, t):
            return
        self._log_message(source, message, t)
        self.flusher.maybe(self.rec)

    def _wanted(self, source: str, message: Message, t: float) -> bool:
        c = self.config
        if isinstance(message, DepthImage | Image):
            return self._due(f"image/{source}/{message.header.frame_id}", t, c.image_rate_hz)
        if isinstance(message, FusedScan | LaserScan):
            return self._due(f"scan/{source}/{type(message).__name__}/{message.header.frame_id}", t, c.scan_rate_hz)
        if isinstance(message, OccupancyGrid) and not c.full_rate:
            key = hash((message.data.tobytes(), message.resolution, message.origin.x, message.origin.y))
            if self._grids.get(source) == key:
                return False
            self._grids[source] = key
        return True

    def _log_message(self, source: str, message: Message, t: float) -> None:
        rr, rec = self.rr, self.rec
        n = 1 if self.config.full_rate else self.config.image_scale
        rec.set_time("time", duration=t)
        self.logged += 1
        if isinstance(message, FusedScan):
            xy = _scan_xy(message.scan, valid_only=False)
            ok = message.scan.valid_mask
            colours = np.array([SOURCE_COLOURS[int(s)] for s in message.source[ok]], dtype=np.uint8)
            rec.log(f"robot/scan/{source}", rr.Points2D(xy[ok], radii=0.01, colors=colours))
            self._log_map_scan(xy[ok])
        elif isinstance(message, LaserScan):
            xy = _scan_xy(message)
            entity = f"robot/scan/{source}"
            if message.header.frame_id.endswith(REGISTRATION_SUFFIX):
                entity += "/registration"  # a pseudo-laser's second scan, beside its obstacle scan
            rec.log(entity, rr.Points2D(xy, radii=0.01))
            if message.header.frame_id == "laser":
                self._log_map_scan(xy)
        elif isinstance(message, PoseStamped):
            self._log_pose(source, message)
        elif isinstance(message, PathMessage):
            rec.log(f"map/path/{source}", rr.LineStrips2D([message.points]))
        elif isinstance(message, ObstacleList):
            pts = np.array([[o.x, o.y] for o in message.obstacles]).reshape(-1, 2)
            radii = [o.radius for o in message.obstacles]
            rec.log(f"map/obstacles/{source}", rr.Points2D(pts, radii=radii, colors=(220, 20, 60)))
        elif isinstance(message, OccupancyGrid):
            rec.log(f"grid/{source}", rr.Image(_grid_image(message)))
        elif isinstance(message, DepthImage):
            depth = np.nan_to_num(np.asarray(message.depth)[::n, ::n], nan=0.0, posinf=0.0, neginf=0.0)
            mm = np.clip(np.rint(depth * 1000.0), 0, 65535).astype(np.uint16)
            rec.log(f"camera/{source}", rr.DepthImage(mm, meter=1000.0))
        elif isinstance(message, Image):
            rec.log(f"camera/{source}", rr.Image(np.ascontiguousarray(np.asarray(message.data)[::n, ::n])))
        elif isinstance(message, ImuSample):
            self._imu_count += 1
            if self._imu_count % self.config.imu_every == 0:
                for axis, value in zip("xyz", message.angular_velocity, strict=True):
                    rec.log(f"series/imu/gyro_{axis}", rr.Scalars(value))
                for axis, value in zip("xyz", message.linear_acceleration, strict=True):
                    rec.log(f"series/imu/accel_{axis}", rr.Scalars(value))
        elif isinstance(message, AttitudeEstimate):
            rec.log(f"series/attitude/{source}/roll_deg", rr.Scalars(math.degrees(message.attitude.roll)))
            rec.log(f"series/attitude/{source}/pitch_deg", rr.Scalars(math.degrees(message.attitude.pitch)))
        elif isinstance(message, VelocityCommand):
            rec.log("series/command/linear", rr.Scalars(message.linear))
            rec.log("series/command/angular", rr.Scalars(message.angular))
        elif isinstance(message, WheelOdometry):
            rec.log("series/odometry/linear", rr.Scalars(message.linear))
        elif isinstance(message, GasReading):
            rec.log(f"series/gas/{message.species.value}_{message.unit}", rr.Scalars(message.value))
        elif isinstance(message, TemperatureReading):
            rec.log("series/env/temperature_c", rr.Scalars(message.celsius))
        elif isinstance(message, HumidityReading):
            rec.log("series/env/humidity_percent", rr.Scalars(message.relative_percent))
        elif isinstance(message, WaterLevelReading):
            rec.log("series/env/water_depth_m", rr.Scalars(message.depth_m))
        else:
            self.logged -= 1

    def _log_pose(self, source: str, message: PoseStamped) -> None:
        rr, rec = self.rr, self.rec
        p = message.pose
        key = f"{source}_{message.header.frame_id}"
        if source == "slam":
            self._slam_pose = message
        track = self._trajectories.setdefault(key, [])
        track.append((p.x, p.y))
        del track[: max(0, len(track) - self.config.max_trajectory)]
        rec.log(f"map/pose/{key}", rr.Points2D([[p.x, p.y]], radii=0.05))
        rec.log(f"map/heading/{key}", rr.Arrows2D(origins=[[p.x, p.y]], vectors=[[0.3 * math.cos(p.yaw), 0.3 * math.sin(p.yaw)]]))
        if len(track) % 10 == 1:
            rec.log(f"map/trajectory/{key}", rr.LineStrips2D([np.array(track)]))

    def _log_map_scan(self, xy_sensor: np.ndarray) -> None:
        if self._slam_pose is None:
            return
        mount = self.context.robot.mount("lidar")
        sensor = self._slam_pose.pose.compose(
            type(self._slam_pose.pose)(mount.x, mount.y, math.radians(mount.yaw_deg))
        )
        xy = xy_sensor @ sensor.as_matrix()[:2, :2].T + np.array([sensor.x, sensor.y])
        self.rec.log("map/scan", self.rr.Points2D(xy, radii=0.01, colors=(0, 200, 255)))

    def on_run_end(self, summary: dict[str, Any]) -> None:
        if self.rec is None:
            return
        self.rec.set_time("time", duration=float(summary.get("sim_time_s", 0.0)))
        for key, track in self._trajectories.items():
            if track:
                self.rec.log(f"map/trajectory/{key}", self.rr.LineStrips2D([np.array(track)]))
        self.rec.log("events", self.rr.TextLog(f"run {summary.get('status')}: {summary.get('error') or ''}"))
        self.rec.flush()

    def on_close(self) -> None:
        if getattr(self, "rec", None) is not None:
            self.rec.flush()
            self.rec = None
        live = getattr(self, "live", None)
        if live is not None and live.web is not None:
            live.web.close()

    def report(self) -> dict[str, Any]:
        return {"recording": str(self.file) if self.file else None, "recording_url": self.url,
                "recording_web_viewer": self.web_url}


def _scan_xy(scan: LaserScan, *, valid_only: bool = True) -> np.ndarray:
    r = scan.ranges.astype(np.float64)
    a = scan.angles
    xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
    return xy[scan.valid_mask] if valid_only else xy


def _grid_image(grid: OccupancyGrid) -> np.ndarray:
    data = grid.data[::-1]
    img = np.full(data.shape, 128, dtype=np.uint8)
    known = data >= 0
    img[known] = (255 - data[known].astype(np.int32) * 255 // 100).astype(np.uint8)
    return img


PLUGINS = [RerunRecorder]
