"""Depth image -> pseudo-laser, the paper's variant (Jia et al. 2022, section 3.3, eqs. 1-8).

The paper projects the depth image onto the vertical plane at the detection distance
``D = d + r`` in front of the camera (d: camera to the robot's front, r: minimum turning radius)
and keeps a fixed band of image rows: those that show heights between the climbable step ``h2``
and the robot's top on that plane. Per column it takes the nearest depth inside the band (eq. 4),
turns it into a lateral offset and a bearing with the pinhole model (eqs. 5-6) and files it into
the LIDAR's 0.5 deg slots (eqs. 7-8), after moving it into the robot base frame.

The equations, and how each is read (see ../shared/docs/paper-notes.md):

- eq. 2 ``alpha = atan(D / h1)``: angle from the vertical of the lower edge of the field of view,
  which the paper's Figure 5 has meet the floor at ``D``;
- eq. 1 ``h4 = h1 + D * tan(alpha + theta - pi/2)``: height of the image's upper edge on the plane
  (theta = vertical field of view = up + down shooting angles), i.e. the image spans heights
  [0, h4] there and image rows map linearly to heights;
- eq. 3 ``h3 = h4 - h_top - D * tan(beta)``: the part of the projection above the robot's reach.
  The paper writes the camera height h1 for the top (its camera sits on top of the robot); ours
  sits below the top, so ``h_top`` = robot top + ``top_margin`` (set ``top_height`` to the
  camera height and ``top_margin`` to 0 for the literal formula). ``beta`` is the live pitch; we
  use the REP-103 sign (positive = nose down), the sign with which eq. 3 compensates the tilt:
  nose down shifts the scene up in the image, so more rows are kept. Only the top of the band is
  corrected; the paper leaves the lower edge where it is;
- row band ``[rows * h2 / h4, rows * (h4 - h3) / h4]`` counted from the image's *bottom* row,
  rounded inwards: rows whose whole height interval lies in [h2, h_top];
- eq. 4 nearest depth per column inside the band; eq. 5 (garbled) read as
  ``u = (col - cx) * z / fx, v = 0, w = z``; eq. 6 ``theta = atan(u / w)`` (positive to the
  image's right, i.e. clockwise); eqs. 7-8 slot ``N = round(2 * theta_deg) mod 720`` and range
  ``sqrt(u^2 + w^2)``. In the plugin the bearing and range are those of the point after the move
  to the base frame (the text after eq. 8), in trenchbot's slot layout (:mod:`.scan_layout`).

Two choices the paper leaves open:

- Detection distance. Eqs. 1-2 assume the lower edge of the field of view meets the floor at
  ``D``. Our crawler turns on the spot (r = 0), which would put ``D`` 3 cm in front of the camera,
  inside its 0.6 m minimum range. By default (``turning_radius: null``) ``D`` is therefore the
  distance where the lower edge of the mounted camera's view meets the floor,
  ``h1 / tan(theta_down + mount pitch)``, which makes eqs. 1-3 exact at ``D``; setting
  ``turning_radius`` uses ``D = d + r`` as printed.
- Floor. A fixed row band below the horizon sees the floor beyond the distance where its lowest
  row meets it; those returns would be phantom walls across the trench. We cut each column's
  depths short of that distance by ``floor_margin`` (not in the paper). ``floor_cut: live``
  (default) computes the distance per column with the live roll and pitch, so a nose-down robot
  loses range instead of seeing phantoms; ``floor_cut: level`` computes it once for a level robot
  (on the simulated bench, under 1 deg of nose-down pitch then puts phantoms ~1 m ahead: the
  paper's method as printed has no defence against it); ``max_depth`` replaces the cut by a fixed
  depth limit. The geometric variant needs none of this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field
from trenchbot.core.errors import PerceptionError
from trenchbot.core.messages import Attitude, CameraIntrinsics, DepthImage
from trenchbot.plugins.perception.pseudo_laser_common import (
    BODY_FROM_OPTICAL,
    PseudoLaserBase,
    PseudoLaserConfig,
    valid_depth_mask,
)
from trenchbot.plugins.perception.scan_layout import bin_min_range, paper_slot

FloatArray = npt.NDArray[np.float64]


# --------------------------------------------------------------------------- the equations


def eq2_alpha(detection_distance: float, camera_height: float) -> float:
    """Eq. 2: ``alpha = atan((d + r) / h1)``."""
    return math.atan(detection_distance / camera_height)


def eq1_projection_height(camera_height: float, detection_distance: float, vfov: float) -> float:
    """Eq. 1: ``h4 = h1 + (d + r) * tan(alpha + theta - pi/2)``, with alpha from eq. 2."""
    alpha = eq2_alpha(detection_distance, camera_height)
    return camera_height + detection_distance * math.tan(alpha + vfov - math.pi / 2)


def eq3_out_of_reach(h4: float, top_height: float, pitch: float, detection_distance: float) -> float:
    """Eq. 3: ``h3 = h4 - h_top - tan(beta) * (d + r)`` (beta: pitch, positive nose down)."""
    return h4 - top_height - math.tan(pitch) * detection_distance


def row_band(rows: int, h2: float, h3: float, h4: float) -> tuple[int, int]:
    """The available rows ``[rows * h2 / h4, rows * (h4 - h3) / h4]``, counted from the bottom.

    Returned half-open, ``lo <= b < hi``, rounded inwards and clipped to the image; ``lo == hi``
    means an empty band.
    """
    if h4 <= 0:
        raise PerceptionError(f"pseudo-laser-paper: projection height h4 = {h4:.3f} m is not positive")
    lo = math.ceil(rows * h2 / h4 - 1e-9)
    hi = math.floor(rows * (h4 - h3) / h4 + 1e-9)
    lo = min(max(lo, 0), rows)
    hi = min(max(hi, lo), rows)
    return lo, hi


def band_rows_from_top(rows: int, band: tuple[int, int]) -> slice:
    """The band as a slice of image rows (row 0 = top of the image)."""
    lo, hi = band
    return slice(rows - hi, rows - lo)


def eq4_nearest_depth(
    depth: npt.ArrayLike, rows: slice, z_min: float, z_max: float | npt.NDArray[np.float64]
) -> FloatArray:
    """Eq. 4: per column, the nearest valid depth inside the band (nan where the column has none).

    ``z_max`` may be one limit or one per column.
    """
    band = np.asarray(depth, dtype=np.float32)[rows]
    if band.shape[0] == 0:
        return np.full(np.asarray(depth).shape[1], np.nan)
    masked = np.where(valid_depth_mask(band, z_min, z_max), band, np.inf)
    nearest: FloatArray = masked.min(axis=0).astype(np.float64)
    nearest[~np.isfinite(nearest)] = np.nan
    return nearest


def eq5_camera_plane(columns: npt.ArrayLike, depth: npt.ArrayLike, fx: float, cx: float) -> tuple[FloatArray, FloatArray]:
    """Eq. 5 (read as the pinhole model): ``u = (col - cx) * z / fx``, ``w = z`` (u to the right)."""
    z = np.asarray(depth, dtype=np.float64)
    return (np.asarray(columns, dtype=np.float64) - cx) * z / fx, z


def eq6_bearing_deg(u: npt.ArrayLike, w: npt.ArrayLike) -> FloatArray:
    """Eq. 6: ``theta = atan(u / w)`` in degrees, positive to the image's right (clockwise from above)."""
    return np.degrees(np.arctan2(np.asarray(u, dtype=np.float64), np.asarray(w, dtype=np.float64)))


def eq7_slot(bearing_deg: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Eq. 7: ``N = 720 * theta / 360 = 2 * theta``, rounded, modulo 720."""
    return paper_slot(bearing_deg)


def eq8_range(u: npt.ArrayLike, w: npt.ArrayLike) -> FloatArray:
    """Eq. 8: ``laser_depth[N] = sqrt(u^2 + w^2)``."""
    return np.hypot(np.asarray(u, dtype=np.float64), np.asarray(w, dtype=np.float64))


# --------------------------------------------------------------------------- camera geometry


def shooting_angles(k: CameraIntrinsics) -> tuple[float, float]:
    """(up, down) half angles (rad) of the vertical field of view, from the image's edge rows."""
    up = math.atan((k.cy + 0.5) / k.fy)
    down = math.atan((k.height - 0.5 - k.cy) / k.fy)
    return up, down


@dataclass(slots=True, frozen=True)
class BandGeometry:
    """Everything of eqs. 1-3 that does not change with the pitch, for one set of intrinsics."""

    camera_height: float
    front_distance: float  # d
    turning_radius: float  # r
    vfov: float  # theta
    h2: float
    h_top: float
    h4: float
    max_depth: float

    @property
    def detection_distance(self) -> float:
        return self.front_distance + self.turning_radius

    def band(self, rows: int, pitch: float) -> tuple[int, int]:
        h3 = eq3_out_of_reach(self.h4, self.h_top, pitch, self.detection_distance)
        return row_band(rows, self.h2, h3, self.h4)


class PseudoLaserPaper(PseudoLaserBase):
    """Depth image -> 720-slot pseudo-laser in the base frame, the paper's row-band method (eqs. 1-8)."""

    name: ClassVar[str] = "pseudo-laser-paper"

    class Config(PseudoLaserConfig):
        turning_radius: float | None = Field(
            None, ge=0, description="r of eqs. 1-3 (m); null = D where the view's lower edge meets the floor"
        )
        max_depth: float | None = Field(
            None, gt=0, description="fixed farthest depth (m); null = cut where the band's lowest row meets the floor"
        )
        floor_cut: Literal["live", "level"] = Field(
            "live", description="floor distance from the live roll/pitch, or once for a level robot"
        )
        floor_margin: float = Field(0.05, ge=0, description="kept short of the floor distance")

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        self._geometry: dict[CameraIntrinsics, BandGeometry] = {}
        self.last_band: tuple[int, int] = (0, 0)

    def geometry(self, k: CameraIntrinsics) -> BandGeometry:
        cached = self._geometry.get(k)
        if cached is not None:
            return cached
        m = self.mount
        h1 = m.z
        if h1 <= 0:
            raise PerceptionError(f"{self.instance_id}: camera mount height {h1} m must be above the floor")
        up, down = shooting_angles(k)
        vfov = up + down
        front = self.context.robot.length / 2.0 - m.x
        mount_pitch = math.radians(m.pitch_deg)
        if self.config.turning_radius is None:
            depression = down + mount_pitch
            if depression <= 0:
                raise PerceptionError(
                    f"{self.instance_id}: the camera's view never meets the floor (lower edge "
                    f"{math.degrees(depression):.1f} deg below horizontal): set turning_radius"
                )
            radius = h1 / math.tan(depression) - front
        else:
            radius = self.config.turning_radius
        distance = front + radius
        if distance <= 0:
            raise PerceptionError(f"{self.instance_id}: detection distance d + r = {distance:.3f} m is not positive")
        h4 = eq1_projection_height(h1, distance, vfov)
        h_top = self.top_height + self.config.top_margin
        geo = BandGeometry(h1, front, radius, vfov, self.step_height, h_top, h4, math.inf)
        max_depth = self.config.max_depth
        if max_depth is None:
            max_depth = float(self.floor_depth(k, geo.band(k.height, 0.0), 0.0, 0.0).min()) - self.config.floor_margin
        geo = BandGeometry(h1, front, radius, vfov, self.step_height, h_top, h4, max_depth)
        self._geometry[k] = geo
        return geo

    def floor_depth(self, k: CameraIntrinsics, band: tuple[int, int], roll: float, pitch: float) -> np.ndarray:
        """Per column, the optical depth at which the band's lowest row meets the floor (inf: never).

        The robot is tilted by (roll, pitch) about its base_link origin on a level floor.
        """
        if band[1] <= band[0]:
            return np.full(k.width, np.inf)
        lowest_row = k.height - band[0] - 1
        rays = np.stack(
            [(np.arange(k.width) - k.cx) / k.fx, np.full(k.width, (lowest_row - k.cy) / k.fy), np.ones(k.width)]
        )
        level_from_optical, origin = self._level_from_optical(roll, pitch)
        down = (level_from_optical @ rays)[2]
        with np.errstate(divide="ignore"):
            return np.where(down < -1e-9, origin[2] / -down, np.inf)

    def _level_from_optical(self, roll: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
        tilt = Attitude(roll, pitch, 0.0).as_matrix()
        m = self.mount.transform().as_matrix()
        return tilt @ m[:3, :3] @ BODY_FROM_OPTICAL, tilt @ m[:3, 3]

    def ranges_from_depth(self, image: DepthImage, roll: float, pitch: float) -> np.ndarray:
        k = image.intrinsics
        geo = self.geometry(k)
        band = geo.band(k.height, pitch)
        self.last_band = band
        rows = band_rows_from_top(k.height, band)
        if self.config.max_depth is None and self.config.floor_cut == "live":
            cut = self.floor_depth(k, band, roll, pitch) - self.config.floor_margin
            z_max: float | np.ndarray = np.minimum(cut, image.range_max)
        else:
            z_max = min(image.range_max, geo.max_depth)
        nearest = eq4_nearest_depth(image.depth, rows, image.range_min, z_max)
        columns = np.nonzero(np.isfinite(nearest))[0]
        if columns.size == 0:
            return np.full(self.layout.count, np.nan, dtype=np.float32)
        u, w = eq5_camera_plane(columns, nearest[columns], k.fx, k.cx)
        # Camera plane (w forward, u right) -> base frame, then eqs. 6-8 on the moved point.
        m = self.mount
        cy, sy = math.cos(math.radians(m.yaw_deg)), math.sin(math.radians(m.yaw_deg))
        x = m.x + cy * w + sy * u
        y = m.y + sy * w - cy * u
        return bin_min_range(x, y, self.layout)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["last_band_rows_from_bottom"] = list(self.last_band)
        return out


PLUGINS = [PseudoLaserPaper]
