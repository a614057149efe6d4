"""The 720-slot laser array shared by the LIDAR, the pseudo-laser and the fused scan.

The RPLIDAR A2 gives 0.5 deg bins over 360 deg, so the paper's ``laser_depth[N]`` has 720 slots
and eq. 7 puts bearing theta (deg) into slot ``N = round(2 * theta) mod 720``. trenchbot's
``LaserScan`` starts at ``angle_min = -pi`` like the loopback and simulated LIDARs, so slot ``i``
points at ``-pi + i * 0.5 deg``; the paper's ``N`` is slot ``(N + 360) mod 720`` here.
:class:`SlotLayout` does that arithmetic for any layout, and :func:`bin_min_range` keeps the
nearest return per slot (several image columns or points fall into one 0.5 deg slot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import Header, LaserScan

FloatArray = npt.NDArray[np.float64]


@dataclass(slots=True, frozen=True)
class SlotLayout:
    """``count`` equal angular slots starting at ``angle_min`` (rad, slot centre), ``increment`` apart."""

    count: int = 720
    angle_min: float = -math.pi
    increment: float = 2.0 * math.pi / 720

    @staticmethod
    def of(scan: LaserScan) -> SlotLayout:
        return SlotLayout(int(scan.ranges.size), float(scan.angle_min), float(scan.angle_increment))

    @property
    def wraps(self) -> bool:
        """True when the slots cover the full circle (index arithmetic is modulo ``count``)."""
        return abs(self.count * self.increment - 2.0 * math.pi) < 1e-6

    def angles(self) -> FloatArray:
        return np.asarray(self.angle_min + np.arange(self.count) * self.increment, dtype=np.float64)

    def index(self, bearing: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Slot of each bearing (rad): nearest slot centre; -1 outside a partial layout."""
        raw = np.rint((np.asarray(bearing, dtype=np.float64) - self.angle_min) / self.increment).astype(np.int64)
        if self.wraps:
            return np.mod(raw, self.count)
        return np.where((raw >= 0) & (raw < self.count), raw, -1)

    def empty_scan(self, header: Header, range_min: float, range_max: float, scan_time: float = 0.0) -> LaserScan:
        return LaserScan(
            header,
            angle_min=self.angle_min,
            angle_max=self.angle_min + (self.count - 1) * self.increment,
            angle_increment=self.increment,
            time_increment=0.0,
            scan_time=scan_time,
            range_min=range_min,
            range_max=range_max,
            ranges=np.full(self.count, np.nan, dtype=np.float32),
        )


def paper_slot(bearing_deg: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Eq. 7 as printed: ``N = 720 * theta / 360 = 2 * theta`` (deg), rounded, modulo 720."""
    return np.mod(np.rint(2.0 * np.asarray(bearing_deg, dtype=np.float64)).astype(np.int64), 720)


@numba.njit(cache=True, nogil=True)
def _bin_min(x: FloatArray, y: FloatArray, angle_min: float, increment: float, count: int, wraps: bool,
             out: npt.NDArray[np.float32]) -> None:  # pragma: no cover - compiled
    for k in range(x.size):
        xi = x[k]
        yi = y[k]
        r = math.sqrt(xi * xi + yi * yi)
        if not (r > 0.0):
            continue
        idx = math.floor((math.atan2(yi, xi) - angle_min) / increment + 0.5)
        if wraps:
            idx %= count
        elif idx < 0 or idx >= count:
            continue
        if not (out[idx] <= r):  # also replaces nan
            out[idx] = r


def bin_min_range(x: npt.ArrayLike, y: npt.ArrayLike, layout: SlotLayout) -> npt.NDArray[np.float32]:
    """Nearest range per slot of planar points (x, y) (m, from the layout's origin); nan where empty."""
    xs = np.ascontiguousarray(x, dtype=np.float64).ravel()
    ys = np.ascontiguousarray(y, dtype=np.float64).ravel()
    if xs.shape != ys.shape:
        raise PerceptionError(f"bin_min_range: x and y differ in size ({xs.size} vs {ys.size})")
    out = np.full(layout.count, np.nan, dtype=np.float32)
    _bin_min(xs, ys, float(layout.angle_min), float(layout.increment), int(layout.count), layout.wraps, out)
    return out


def scan_to_base_points(scan: LaserScan, x: float, y: float, yaw: float) -> tuple[FloatArray, FloatArray]:
    """Valid returns of ``scan`` as base-frame x, y arrays, for a sensor mounted at (x, y, yaw)."""
    mask = scan.valid_mask
    angles = scan.angles[mask] + yaw
    ranges = scan.ranges[mask].astype(np.float64)
    return x + ranges * np.cos(angles), y + ranges * np.sin(angles)
