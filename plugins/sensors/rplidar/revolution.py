"""Measurements -> revolutions -> LaserScan (REP-103, base frame, 720 slots of 0.5 degrees).

The RPLIDAR measures clockwise seen from above (hardware.md 1.8); REP-103 angles are
counter-clockwise, so the lidar-frame angle is ``-theta``. The profile's lidar mount (x, y, yaw)
then moves every point into ``base_link``, and the points are binned by their bearing from the
base origin into the paper's 720 slots (section 3.3: resolution 0.5 degrees), keeping the nearest
return of each slot. ``angle_min = -pi`` and beam ``i`` points at ``-pi + i * pi / 360``, as the
loopback and simulated lidars do.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from trenchbot.core.messages import FloatArray, Header, LaserScan
from trenchbot.plugins.sensors.rplidar.protocol import Measurement

SLOTS = 720
SLOT_WIDTH = 2.0 * math.pi / SLOTS


@dataclass(slots=True)
class Revolution:
    """One turn of the head, in the device's terms (clockwise degrees, mm; zero distance = no return)."""

    angles_deg: FloatArray
    distances_mm: FloatArray
    qualities: np.ndarray
    first_stamp: float
    last_stamp: float

    @property
    def valid(self) -> np.ndarray:
        return self.distances_mm > 0

    def as_json(self) -> dict[str, list[float] | list[int]]:
        """The ``probe lidar --scans`` line: device degrees, metres, qualities; invalid points left out."""
        keep = self.valid
        return {
            "angles_deg": [float(a) for a in self.angles_deg[keep]],
            "ranges_m": [float(d) / 1000.0 for d in self.distances_mm[keep]],
            "qualities": [int(q) for q in self.qualities[keep]],
        }


class RevolutionAssembler:
    """Groups measurements into revolutions.

    ``split="start"`` (standard scans) begins a revolution at each node with the S flag and where
    the angle wraps past 360 degrees (a start node lost to corruption must not merge two turns),
    and drops nodes before the first of them. ``split="wrap"`` (express scans, whose S flag appears
    only once) begins one where the angle wraps, once an S flag has been seen, and at an S flag.
    A wrap is an angle more than 180 degrees below the one before it.
    """

    def __init__(self, split: str = "start", *, min_points: int = 1) -> None:
        if split not in ("start", "wrap"):
            raise ValueError(f"split must be 'start' or 'wrap', got {split!r}")
        self.split = split
        self.min_points = min_points
        self._cur: list[Measurement] = []
        self._first = 0.0
        self._last = 0.0
        self._started = False
        self._prev_angle = -1.0

    def reset(self) -> None:
        self._cur = []
        self._started = False
        self._prev_angle = -1.0

    def feed(self, measurements: Iterable[Measurement], stamp: float) -> list[Revolution]:
        done: list[Revolution] = []
        by_start = self.split == "start"
        for m in measurements:
            wrapped = self._prev_angle >= 0 and m.angle_deg < self._prev_angle - 180.0
            new = m.start or (wrapped and (by_start or self._started))
            self._prev_angle = m.angle_deg
            if new:
                if self._started and len(self._cur) >= self.min_points:
                    done.append(self._finish())
                self._cur = []
                self._started = True
                self._first = stamp
            if self._started:
                self._cur.append(m)
                self._last = stamp
        return done

    def _finish(self) -> Revolution:
        cur = self._cur
        return Revolution(
            angles_deg=np.array([m.angle_deg for m in cur], dtype=np.float64),
            distances_mm=np.array([m.distance_mm for m in cur], dtype=np.float64),
            qualities=np.array([m.quality for m in cur], dtype=np.int64),
            first_stamp=self._first,
            last_stamp=self._last,
        )


def revolution_to_scan(
    rev: Revolution,
    *,
    stamp: float,
    scan_time: float,
    mount_xy: tuple[float, float] = (0.0, 0.0),
    mount_yaw: float = 0.0,
    frame_id: str = "base_link",
    range_min: float = 0.15,
    range_max: float = 12.0,
) -> LaserScan:
    """Bin a revolution into 720 slots in the frame the mount (x, y, yaw in rad) places the lidar in.

    Ranges are measured from the frame's origin; a slot with no valid return holds ``nan``;
    intensities carry the 6-bit quality of the return kept.
    """
    r = rev.distances_mm / 1000.0
    keep = (rev.distances_mm > 0) & (r >= range_min) & (r <= range_max)
    theta = -np.radians(rev.angles_deg[keep]) + mount_yaw  # clockwise device -> counter-clockwise frame
    r = r[keep]
    x = mount_xy[0] + r * np.cos(theta)
    y = mount_xy[1] + r * np.sin(theta)
    rng = np.hypot(x, y)
    bearing = np.arctan2(y, x)
    slot = np.rint((bearing + math.pi) / SLOT_WIDTH).astype(np.int64) % SLOTS
    ranges = np.full(SLOTS, np.inf)
    np.minimum.at(ranges, slot, rng)
    intensities = np.zeros(SLOTS, dtype=np.float32)
    hit = np.isfinite(ranges)
    if hit.any():
        # quality of the kept (nearest) return per slot
        order = np.lexsort((rng, slot))
        first = np.ones(order.size, dtype=bool)
        first[1:] = slot[order][1:] != slot[order][:-1]
        intensities[slot[order][first]] = rev.qualities[keep][order][first]
    ranges[~hit] = np.nan
    return LaserScan(
        Header(stamp, frame_id),
        angle_min=-math.pi,
        angle_max=-math.pi + (SLOTS - 1) * SLOT_WIDTH,
        angle_increment=SLOT_WIDTH,
        time_increment=scan_time / SLOTS,
        scan_time=scan_time,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges.astype(np.float32),
        intensities=intensities,
    )
