"""LIDAR / pseudo-laser fusion (paper eq. 9) with the provenance of every slot.

Both scans are first moved into the robot base frame (the text after eq. 8): the LIDAR scan with
the robot's ``lidar`` mount, the pseudo scan already is (frame ``base_link_depth``). Then, slot
by slot::

    laser[N] = laser_depth[N]   if laser[N] - laser_depth[N] > margin      (eq. 9, margin 0.05 m)
    laser[N] = laser_depth[N]   if laser[N] is invalid and laser_depth[N] is valid   (fill)
    laser[N] = laser[N]         otherwise

and ``source[N]`` says which (``ScanSource.LIDAR``, ``DEPTH`` or ``NONE``). The result is one
``FusedScan`` per LIDAR scan, in frame ``output_frame`` (``base_link``), stamped with the LIDAR
scan's stamp; the runtime hands it to SLAM.

Staleness: a depth frame describes the world at its own stamp. A pseudo scan whose stamp differs
from the LIDAR scan's by more than ``max_pseudo_age_s`` (default 0.25 s: two and a half LIDAR
revolutions, or more than seven depth frames at 30 Hz) is not used; the LIDAR scan then passes
through alone (all slots LIDAR or NONE) and the ``stale_pseudo`` counter goes up. Pseudo scans
newer than the LIDAR scan are used within the same limit (the runtime may read the camera first).

Which messages are which is told by ``header.frame_id``: ``lidar_frame`` (``laser``; set it to
``laser_deskewed`` behind ``lidar-deskew``) and ``pseudo_frame`` (``base_link_depth``).

Where the pseudo-laser also emits a registration scan (``pseudo_frame`` + ``_registration``, same
stamp as the pseudo scan in use), the LIDAR scan is fused with it too, and the result rides along
as ``FusedScan.registration``: SLAM registers it, obstacle avoidance keeps the main fusion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from pydantic import Field
from trenchbot.core.errors import PerceptionError
from trenchbot.core.kinds import Perception
from trenchbot.core.messages import REGISTRATION_SUFFIX, FusedScan, Header, LaserScan, Message, ScanSource
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.perception.pseudo_laser_common import PSEUDO_FRAME
from trenchbot.plugins.perception.scan_layout import SlotLayout, bin_min_range, scan_to_base_points

FloatArray = npt.NDArray[np.float64]


def fuse_slots(
    lidar: npt.ArrayLike, depth: npt.ArrayLike, margin: float = 0.05, fill_invalid: bool = True
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """Eq. 9 on two equal-length slot arrays (nan = invalid). Returns (ranges, ScanSource values)."""
    lid = np.asarray(lidar, dtype=np.float32)
    dep = np.asarray(depth, dtype=np.float32)
    if lid.shape != dep.shape:
        raise PerceptionError(f"fuse_slots: LIDAR has {lid.shape} slots, depth {dep.shape}")
    lid_ok = np.isfinite(lid)
    dep_ok = np.isfinite(dep)
    with np.errstate(invalid="ignore"):
        nearer = lid_ok & dep_ok & (lid - dep > margin)
    take_depth = nearer | (~lid_ok & dep_ok) if fill_invalid else nearer
    ranges = np.where(take_depth, dep, np.where(lid_ok, lid, np.nan)).astype(np.float32)
    source = np.full(lid.shape, ScanSource.NONE.value, dtype=np.uint8)
    source[lid_ok] = ScanSource.LIDAR.value
    source[take_depth] = ScanSource.DEPTH.value
    return ranges, source


class ScanFusion(Perception):
    """Fuses the LIDAR scan with the latest depth pseudo-laser (paper eq. 9), keeping per-slot provenance."""

    name: ClassVar[str] = "scan-fusion"
    inputs: ClassVar[tuple[type, ...]] = (LaserScan,)
    outputs: ClassVar[tuple[type, ...]] = (FusedScan,)

    class Config(PluginConfig):
        margin: float = Field(0.05, ge=0, description="eq. 9: depth replaces LIDAR when nearer by more than this (m)")
        fill_invalid: bool = Field(True, description="take the depth value where the LIDAR slot is empty")
        lidar: str = Field("lidar", description="robot mount name of the LIDAR")
        lidar_frame: str = Field("laser", description="frame id of the LIDAR scans to fuse")
        pseudo_frame: str = Field(PSEUDO_FRAME, description="frame id of the pseudo-laser scans")
        max_pseudo_age_s: float = Field(
            0.25, gt=0, description="|LIDAR stamp - pseudo stamp| above which the pseudo scan is not used"
        )
        output_frame: str = Field("base_link", description="frame id of the fused scans")

    config: Config

    def on_configure(self) -> None:
        mount = self.context.robot.mount(self.config.lidar)
        self.lidar_xy_yaw = (mount.x, mount.y, math.radians(mount.yaw_deg))
        self.pseudo: LaserScan | None = None
        self.pseudo_registration: LaserScan | None = None
        self.counters = {
            "scans": 0,
            "fused_with_depth": 0,
            "stale_pseudo": 0,
            "no_pseudo": 0,
            "depth_nearer": 0,
            "depth_filled": 0,
            "ignored_scans": 0,
        }
        self.last: FusedScan | None = None

    def process(self, message: Message) -> Sequence[Message]:
        if not isinstance(message, LaserScan):
            return []
        frame = message.header.frame_id
        if frame == self.config.pseudo_frame:
            self.pseudo = message
            return []
        if frame == self.config.pseudo_frame + REGISTRATION_SUFFIX:
            self.pseudo_registration = message
            return []
        if frame != self.config.lidar_frame:
            self.counters["ignored_scans"] += 1
            return []
        fused = self.fuse(message, self.pseudo, self.pseudo_registration)
        self.last = fused
        return [fused]

    # ------------------------------------------------------------------ fusion

    def lidar_in_base(self, scan: LaserScan) -> tuple[SlotLayout, npt.NDArray[np.float32], bool]:
        """The LIDAR slots in the base frame: (layout, ranges, beams kept their order and timing)."""
        layout = SlotLayout.of(scan)
        x, y, yaw = self.lidar_xy_yaw
        ranges = np.where(scan.valid_mask, scan.ranges, np.nan).astype(np.float32)
        if layout.wraps and abs(x) < 1e-9 and abs(y) < 1e-9 and abs(yaw) < 1e-12:
            return layout, ranges, True
        if not layout.wraps:
            layout = SlotLayout()
        px, py = scan_to_base_points(scan, x, y, yaw)
        return layout, bin_min_range(px, py, layout), False

    def pseudo_slots(self, pseudo: LaserScan, layout: SlotLayout) -> npt.NDArray[np.float32]:
        if SlotLayout.of(pseudo) == layout:
            return np.where(pseudo.valid_mask, pseudo.ranges, np.nan).astype(np.float32)
        px, py = scan_to_base_points(pseudo, 0.0, 0.0, 0.0)
        return bin_min_range(px, py, layout)

    def fuse(self, lidar: LaserScan, pseudo: LaserScan | None, registration: LaserScan | None = None) -> FusedScan:
        """Eq. 9 on one LIDAR scan and the latest pseudo scan, counted. A ``registration`` scan of the
        same depth frame is fused with the same LIDAR slots too and carried as ``FusedScan.registration``."""
        c = self.config
        self.counters["scans"] += 1
        layout, lidar_ranges, in_order = self.lidar_in_base(lidar)
        self.last_lidar_ranges = lidar_ranges  # the LIDAR's own slots of the latest fusion (obstacle layers)
        use_pseudo = pseudo is not None and abs(lidar.header.stamp - pseudo.header.stamp) <= c.max_pseudo_age_s
        if pseudo is None:
            self.counters["no_pseudo"] += 1
        elif not use_pseudo:
            self.counters["stale_pseudo"] += 1
        if not use_pseudo:
            return self._fused(lidar, layout, lidar_ranges, in_order, None)
        assert pseudo is not None
        fused = self._fused(lidar, layout, lidar_ranges, in_order, pseudo)
        self.counters["fused_with_depth"] += 1
        lid_ok = np.isfinite(lidar_ranges)
        from_depth = fused.source == ScanSource.DEPTH.value
        self.counters["depth_nearer"] += int(np.count_nonzero(from_depth & lid_ok))
        self.counters["depth_filled"] += int(np.count_nonzero(from_depth & ~lid_ok))
        if registration is not None and registration.header.stamp == pseudo.header.stamp:
            fused.registration = self._fused(lidar, layout, lidar_ranges, in_order, registration)
        return fused

    def _fused(
        self, lidar: LaserScan, layout: SlotLayout, lidar_ranges: npt.NDArray[np.float32], in_order: bool,
        pseudo: LaserScan | None,
    ) -> FusedScan:
        """The FusedScan of the LIDAR slots (from :meth:`lidar_in_base`) with ``pseudo`` (None: LIDAR alone)."""
        c = self.config
        if pseudo is not None:
            depth = self.pseudo_slots(pseudo, layout)
            ranges, source = fuse_slots(lidar_ranges, depth, c.margin, c.fill_invalid)
            range_max = max(lidar.range_max, pseudo.range_max)
        else:
            ranges = lidar_ranges
            source = np.where(np.isfinite(ranges), ScanSource.LIDAR.value, ScanSource.NONE.value).astype(np.uint8)
            range_max = lidar.range_max
        intensities = np.zeros(0, dtype=np.float32)
        if in_order and lidar.intensities.size == ranges.size:
            intensities = np.where(source == ScanSource.LIDAR.value, lidar.intensities, 0.0).astype(np.float32)
        scan = LaserScan(
            Header(lidar.header.stamp, c.output_frame),
            angle_min=layout.angle_min,
            angle_max=layout.angle_min + (layout.count - 1) * layout.increment,
            angle_increment=layout.increment,
            time_increment=lidar.time_increment if in_order else 0.0,
            scan_time=lidar.scan_time,
            range_min=0.0,
            range_max=float(range_max),
            ranges=ranges,
            intensities=intensities,
        )
        return FusedScan(scan, source)

    def stats(self) -> dict[str, Any]:
        return dict(self.counters)

    def report(self) -> dict[str, Any]:
        """summary.json ``scan_fusion``: the counters; ``stale_pseudo`` + ``no_pseudo`` scans went out LIDAR-only."""
        return {"scan_fusion": {**self.counters, "lidar_only": self.counters["stale_pseudo"] + self.counters["no_pseudo"]}}


PLUGINS = [ScanFusion]
