"""Depth image -> pseudo-laser, the geometric variant: back-project every pixel, keep obstacle heights.

Every valid pixel (row, col, z) is back-projected with the intrinsics to the optical frame
(``x = (col - cx) z / fx``, ``y = (row - cy) z / fy``), moved into ``base_link`` with the camera's
mount (translation and rotation), and levelled with the live roll and pitch from the IMU, so its
z is the height above the floor the robot stands on (the robot is taken to tilt about its
``base_link`` origin on a level floor). Points whose height lies in ``[step_height,
top_height + top_margin]`` are obstacles; they are binned by bearing into the 720 slots, keeping
the nearest planar range. Unlike the paper's fixed row band, this is exact at every distance and
for any tilt, so it never reports the floor and never loses a low obstacle when the robot pitches.

The per-pixel loop is a numba kernel (one pass, no temporaries).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numba
import numpy as np
import numpy.typing as npt
from trenchbot.core.messages import Attitude, DepthImage
from trenchbot.plugins.perception.pseudo_laser_common import (
    BODY_FROM_OPTICAL,
    PseudoLaserBase,
    PseudoLaserConfig,
)

FloatArray = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def _project_and_bin(
    depth: npt.NDArray[np.float32],
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    rotation: FloatArray,
    translation: FloatArray,
    z_min: float,
    z_max: float,
    h_min: float,
    h_max: float,
    angle_min: float,
    increment: float,
    count: int,
    out: npt.NDArray[np.float32],
) -> int:  # pragma: no cover - compiled
    kept = 0
    rows, cols = depth.shape
    r00, r01, r02 = rotation[0, 0], rotation[0, 1], rotation[0, 2]
    r10, r11, r12 = rotation[1, 0], rotation[1, 1], rotation[1, 2]
    r20, r21, r22 = rotation[2, 0], rotation[2, 1], rotation[2, 2]
    tx, ty, tz = translation[0], translation[1], translation[2]
    for r in range(rows):
        ry = (r - cy) / fy
        for c in range(cols):
            z = depth[r, c]
            if not (z >= z_min and z <= z_max):  # also drops nan
                continue
            xo = (c - cx) / fx * z
            yo = ry * z
            height = r20 * xo + r21 * yo + r22 * z + tz
            if height < h_min or height > h_max:
                continue
            px = r00 * xo + r01 * yo + r02 * z + tx
            py = r10 * xo + r11 * yo + r12 * z + ty
            rng = math.sqrt(px * px + py * py)
            idx = math.floor((math.atan2(py, px) - angle_min) / increment + 0.5) % count
            if not (out[idx] <= rng):
                out[idx] = rng
            kept += 1
    return kept


def level_from_optical(mount_transform_matrix: FloatArray, roll: float, pitch: float) -> tuple[FloatArray, FloatArray]:
    """Rotation and translation taking optical-frame points to the levelled base frame."""
    tilt = Attitude(roll, pitch, 0.0).as_matrix()
    rotation = tilt @ mount_transform_matrix[:3, :3] @ BODY_FROM_OPTICAL
    translation = tilt @ mount_transform_matrix[:3, 3]
    return np.ascontiguousarray(rotation), np.ascontiguousarray(translation)


class PseudoLaserGeometric(PseudoLaserBase):
    """Depth image -> 720-slot pseudo-laser: back-projected pixels, levelled by IMU roll/pitch, height-gated."""

    name: ClassVar[str] = "pseudo-laser-geometric"

    class Config(PseudoLaserConfig):
        pass

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        self._mount_matrix = self.mount.transform().as_matrix()
        self.last_kept = 0

    def ranges_from_depth(self, image: DepthImage, roll: float, pitch: float) -> np.ndarray:
        k = image.intrinsics
        rotation, translation = level_from_optical(self._mount_matrix, roll, pitch)
        out = np.full(self.layout.count, np.nan, dtype=np.float32)
        depth = np.ascontiguousarray(image.depth, dtype=np.float32)
        self.last_kept = _project_and_bin(
            depth, float(k.fx), float(k.fy), float(k.cx), float(k.cy), rotation, translation,
            float(image.range_min), float(image.range_max),
            float(self.step_height), float(self.top_height + self.config.top_margin),
            float(self.layout.angle_min), float(self.layout.increment), int(self.layout.count), out,
        )
        return out


PLUGINS = [PseudoLaserGeometric]
