"""What both depth -> pseudo-laser variants share: inputs, parameters, the live attitude, the output scan.

A pseudo-laser stage consumes ``DepthImage`` (metres, optical frame: z forward, x right, y down)
and ``AttitudeEstimate`` (the live roll and pitch; REP-103, positive pitch = nose down), and emits
one 720-slot ``LaserScan`` per depth frame in the frame :data:`PSEUDO_FRAME` (``base_link_depth``):
planar ranges from the ``base_link`` origin, bearing counter-clockwise from the robot's heading,
slot ``i`` at ``-pi + i * 0.5 deg`` (:mod:`.scan_layout`). The distinct frame id is how
``scan-fusion`` tells a pseudo scan from the LIDAR's ``laser`` scans. Slots the camera does not see
hold ``nan``. A variant may emit a second scan per frame, for SLAM registration, in the frame id
with :data:`REGISTRATION_SUFFIX` appended.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.errors import PerceptionError
from trenchbot.core.kinds import Perception
from trenchbot.core.messages import (
    REGISTRATION_SUFFIX,
    AttitudeEstimate,
    DepthImage,
    Header,
    LaserScan,
    Message,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.perception.scan_layout import SlotLayout

PSEUDO_FRAME = "base_link_depth"

# Optical (z forward, x right, y down) -> camera body (x forward, y left, z up).
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class PseudoLaserConfig(PluginConfig):
    """Parameters common to both variants (heights in m above the floor under ``base_link``)."""

    camera: str = Field("depth", description="robot mount name of the depth camera")
    frame_id: str = Field(PSEUDO_FRAME, description="frame id of the emitted pseudo scans")
    step_height: float | None = Field(
        None, ge=0, description="h2: tallest climbable step; lower points are not obstacles (null = robot.max_step)"
    )
    top_height: float | None = Field(
        None, gt=0, description="the robot's top; higher points are not obstacles (null = robot.top_height)"
    )
    top_margin: float = Field(0.05, ge=0, description="clearance added above the robot's top")
    use_attitude: bool = Field(True, description="use the live roll/pitch from AttitudeEstimate messages")
    attitude_timeout_s: float = Field(
        0.5, gt=0, description="an attitude older than this (vs. the depth stamp) is ignored: level is assumed"
    )
    slots: int = Field(720, ge=8, description="slots over 360 deg (720 = the RPLIDAR's 0.5 deg)")


class PseudoLaserBase(Perception):
    """Shared plumbing; subclasses implement :meth:`ranges_from_depth`."""

    inputs: ClassVar[tuple[type, ...]] = (DepthImage, AttitudeEstimate)
    outputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    Config: ClassVar[type[PluginConfig]] = PseudoLaserConfig
    config: PseudoLaserConfig

    def on_configure(self) -> None:
        robot = self.context.robot
        c = self.config
        self.mount = robot.mount(c.camera)
        self.step_height = robot.max_step if c.step_height is None else c.step_height
        self.top_height = robot.top_height if c.top_height is None else c.top_height
        if self.step_height >= self.top_height + c.top_margin:
            raise PerceptionError(
                f"{self.instance_id}: step height {self.step_height} m is not below the robot's top "
                f"{self.top_height} m + margin {c.top_margin} m: no obstacle band is left"
            )
        self.layout = SlotLayout(c.slots, -math.pi, 2.0 * math.pi / c.slots)
        self.attitude: AttitudeEstimate | None = None
        self.registration_ranges: np.ndarray | None = None  # set by ranges_from_depth where a variant makes them
        self.frames = 0
        self.frames_with_attitude = 0
        self.last_time_ms = 0.0
        self.blind_range_m: float | None = None  # set by convert: see blind_range
        self.fov_half_rad: float | None = None  # set by convert
        self.free_slots: np.ndarray | None = None  # set by convert: see seen_free
        self.free_stamp: float | None = None

    # ------------------------------------------------------------------ runtime

    def process(self, message: Message) -> Sequence[Message]:
        if isinstance(message, AttitudeEstimate):
            self.attitude = message
            return []
        if isinstance(message, DepthImage):
            scan = self.convert(message)
            if self.registration_ranges is None:
                return [scan]
            registration = self.layout.empty_scan(
                Header(scan.header.stamp, scan.header.frame_id + REGISTRATION_SUFFIX),
                range_min=scan.range_min, range_max=scan.range_max,
            )
            registration.ranges = self.registration_ranges
            return [scan, registration]
        return []

    def live_roll_pitch(self, stamp: float) -> tuple[float, float]:
        """(roll, pitch) to use for a depth frame at ``stamp``: the latest fresh estimate, else level."""
        att = self.attitude
        if not self.config.use_attitude or att is None:
            return 0.0, 0.0
        if abs(stamp - att.header.stamp) > self.config.attitude_timeout_s:
            return 0.0, 0.0
        return float(att.attitude.roll), float(att.attitude.pitch)

    def convert(self, image: DepthImage, roll: float | None = None, pitch: float | None = None) -> LaserScan:
        """One depth frame -> one pseudo scan. ``roll``/``pitch`` override the live attitude (tests)."""
        if image.depth.ndim != 2 or image.depth.size == 0:
            raise PerceptionError(
                f"{self.instance_id}: depth image at t={image.header.stamp} ({image.header.frame_id!r}) "
                f"has shape {image.depth.shape}, expected rows x cols"
            )
        live_roll, live_pitch = self.live_roll_pitch(image.header.stamp)
        if roll is None and pitch is None and self.attitude is not None and (live_roll or live_pitch):
            self.frames_with_attitude += 1
        roll = live_roll if roll is None else roll
        pitch = live_pitch if pitch is None else pitch
        ranges = self.ranges_from_depth(image, roll, pitch)
        self.frames += 1
        self.blind_range_m = self.blind_range(image)
        k = image.intrinsics
        self.fov_half_rad = math.atan2(max(k.cx, k.width - 1 - k.cx), k.fx)  # horizontal field of view / 2
        self.free_slots = self.seen_free(image, ranges)
        self.free_stamp = image.header.stamp
        scan = self.layout.empty_scan(
            Header(image.header.stamp, self.config.frame_id), range_min=0.0, range_max=self.max_output_range(image)
        )
        scan.ranges = ranges
        return scan

    def seen_free(self, image: DepthImage, ranges: np.ndarray) -> np.ndarray:
        """Per slot: the camera looked along it (a column of valid pixels lies on its bearing) and found
        nothing in the obstacle band (its range is nan). The scan itself keeps nan there (no return); an
        obstacle layer may take these slots as seen free beyond the blind range."""
        k = image.intrinsics
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(image.depth) & (image.depth >= image.range_min) & (image.depth <= image.range_max)
        cols = np.nonzero(valid.any(axis=0))[0]
        free = np.zeros(self.layout.count, dtype=bool)
        if len(cols) == 0:
            return free
        bearing = math.radians(self.mount.yaw_deg) + np.arctan2(-(cols - k.cx), k.fx)  # optical x is to the right
        slots = np.floor((bearing - self.layout.angle_min) / self.layout.increment + 0.5).astype(np.int64)
        free[slots % self.layout.count] = True
        return free & np.isnan(ranges)

    def blind_range(self, image: DepthImage) -> float:
        """Depth along the camera's axis (m) inside which it cannot see the whole obstacle band
        [step_height, top_height + top_margin]: the image's minimum depth, or nearer still where the
        vertical field of view does not yet span the band (the mount's pitch shifts that field).

        A pixel ray that passes through a point nearer than this saw nothing there: obstacle
        layers must not take such a ray for the camera seeing the point free."""
        k = image.intrinsics
        pitch = math.radians(self.mount.pitch_deg)  # positive: nose (and the optical axis) down
        up = math.atan2(k.cy, k.fy) - pitch  # elevation of the top row above the horizontal
        down = math.atan2(k.height - 1 - k.cy, k.fy) + pitch  # depression of the bottom row
        blind = float(image.range_min)
        band_top = self.top_height + self.config.top_margin - self.mount.z
        band_bottom = self.mount.z - self.step_height
        for extent, angle in ((band_top, up), (band_bottom, down)):
            if extent <= 0:
                continue
            blind = max(blind, extent / math.tan(angle) if angle > 1e-6 else math.inf)
        return blind

    def max_output_range(self, image: DepthImage) -> float:
        """Farthest planar range a pixel can give: the widest column at the camera's range_max."""
        k = image.intrinsics
        widest = max(abs(0.0 - k.cx), abs(k.width - 1 - k.cx)) / k.fx
        return float(image.range_max * math.hypot(1.0, widest) + math.hypot(self.mount.x, self.mount.y))

    def ranges_from_depth(self, image: DepthImage, roll: float, pitch: float) -> np.ndarray:
        raise NotImplementedError

    def stats(self) -> dict[str, Any]:
        return {"frames": self.frames, "frames_with_attitude": self.frames_with_attitude}


def valid_depth_mask(depth: np.ndarray, range_min: float, range_max: float | np.ndarray) -> np.ndarray:
    """True where a depth pixel is a return inside the camera's range (0 and nan mean none)."""
    with np.errstate(invalid="ignore"):
        mask: np.ndarray = np.isfinite(depth) & (depth >= range_min) & (depth <= range_max)
    return mask
