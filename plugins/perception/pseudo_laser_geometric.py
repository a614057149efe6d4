"""Depth image -> pseudo-laser, the geometric variant: back-project every pixel, keep obstacle heights.

Every valid pixel (row, col, z) is back-projected with the intrinsics to the optical frame
(``x = (col - cx) z / fx``, ``y = (row - cy) z / fy``), moved into ``base_link`` with the camera's
mount (translation and rotation), and levelled with the live roll and pitch from the IMU, so its
z is the height above the floor the robot stands on (the robot is taken to tilt about its
``base_link`` origin on a level floor). Points whose height lies in ``[step_height,
top_height + top_margin]`` are obstacles; they are binned by bearing into the 720 slots, keeping
the nearest planar range. Unlike the paper's fixed row band, this is exact at every distance and
for any tilt, so it never reports the floor and never loses a low obstacle when the robot pitches.

"The nearest pixel in the slot" is conservative for obstacle avoidance but has two biases, both
measured on the simulated trench (docs/perception.md); two options remove them:

- A 0.5 deg slot holds two or three pixel columns of the 320-pixel camera. The nearest of them lies
  at the slot's outer edge on a wall beside the robot, but is filed at the slot's centre bearing, so
  the wall is drawn bent inwards by up to ``range * 0.25 deg``. ``slot_sampling: ray`` keeps only the
  pixels within half a pixel of the slot's centre ray, as a laser beam would.
- The nearest of a slot's tens of noisy pixels (rows at different heights on the same surface) lies
  about two sigma short. With ``gate_sigmas`` > 0 the slot's range is the mean of the pixels within
  that many sigma of the nearest, with sigma from the camera's axial noise model ``depth_sigma``.

Both stay off by default: with them, obstacles read up to half a slot narrower and a few millimetres
farther, and in Table 2 the traditional fusion's DWA drove up beside a box and stuck there in 3 of 25
30 m missions (none with the defaults). ``registration_scan`` (on by default) gives SLAM a second
pseudo scan with both, from the same pass over the image, while obstacle avoidance keeps the nearest
pixel: over ten 30 m Table 2 missions the SLAM's along-track error at the goal fell from 0.110 to
0.061 m (mean abs).

The per-pixel loop is a numba kernel (one pass over the image, and one over the kept pixels per gate).
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field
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
    ray_sampling: bool,
    sigma_a: float,
    sigma_b: float,
    gate_sigmas: float,
    out: npt.NDArray[np.float32],
    reg_gate_sigmas: float,
    reg_out: npt.NDArray[np.float32],
) -> int:  # pragma: no cover - compiled
    kept = 0
    rows, cols = depth.shape
    gate = gate_sigmas > 0.0
    registration = reg_out.size > 0  # a second, ray-sampled set of slots (gated by reg_gate_sigmas)
    reg_gate = registration and reg_gate_sigmas > 0.0
    buffer_len = rows * cols if gate else 0  # the gate's second pass needs each pixel's slot and range
    pixel_slot = np.full(buffer_len, -1, dtype=np.int64)
    pixel_range = np.empty(buffer_len, dtype=np.float64)
    reg_len = rows * cols if reg_gate else 0
    reg_slot = np.full(reg_len, -1, dtype=np.int64)
    reg_range = np.empty(reg_len, dtype=np.float64)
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
            bearing = math.atan2(py, px)
            slot = (bearing - angle_min) / increment
            nearest = math.floor(slot + 0.5)
            idx = nearest % count
            if ray_sampling or registration:
                # is the pixel's bearing within half a pixel pitch of the slot's centre ray? The pitch is
                # d(bearing)/d(column): the next column moves the point by (r00, r10) z / fx in the plane
                step = z / fx
                pitch = abs(px * r10 * step - py * r00 * step) / (rng * rng) / increment
                on_ray = abs(slot - nearest) <= 0.5 * pitch
                if registration and on_ray:
                    if not (reg_out[idx] <= rng):
                        reg_out[idx] = rng
                    if reg_gate:
                        reg_slot[r * cols + c] = idx
                        reg_range[r * cols + c] = rng
                if ray_sampling and not on_ray:
                    continue
            if not (out[idx] <= rng):
                out[idx] = rng
            if gate:
                pixel_slot[r * cols + c] = idx
                pixel_range[r * cols + c] = rng
            kept += 1
    if gate:
        _gate_slots(out, pixel_slot, pixel_range, gate_sigmas, sigma_a, sigma_b)
    if reg_gate:
        _gate_slots(reg_out, reg_slot, reg_range, reg_gate_sigmas, sigma_a, sigma_b)
    return kept


@numba.njit(cache=True, nogil=True)
def _gate_slots(
    out: npt.NDArray[np.float32],
    pixel_slot: npt.NDArray[np.int64],
    pixel_range: FloatArray,
    gate_sigmas: float,
    sigma_a: float,
    sigma_b: float,
) -> None:  # pragma: no cover - compiled
    # The nearest of many noisy pixels lies about two sigma short of the surface; average the
    # pixels within gate_sigmas sigma(range) of that minimum instead (the nearest surface).
    count = out.size
    total = np.zeros(count)
    weight = np.zeros(count)
    for k in range(pixel_slot.size):
        idx = pixel_slot[k]
        if idx < 0:
            continue
        near = out[idx]
        offset = near - 0.4
        if pixel_range[k] <= near + gate_sigmas * (sigma_a + sigma_b * offset * offset):
            total[idx] += pixel_range[k]
            weight[idx] += 1.0
    for idx in range(count):
        if weight[idx] > 0.0:
            out[idx] = total[idx] / weight[idx]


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
        slot_sampling: Literal["nearest", "ray"] = Field(
            "nearest",
            description="nearest: the nearest pixel anywhere in the slot (conservative for obstacles, biased "
            "toward the slot's edge); ray: the nearest of the pixels on the slot's centre ray (within half a "
            "pixel), like a laser beam",
        )
        depth_sigma: tuple[float, float] = Field(
            (0.0012, 0.0019), description="axial depth noise sigma(z) = a + b (z - 0.4)^2 in m, the Astra's [a, b]"
        )
        gate_sigmas: float = Field(
            0.0, ge=0, description="a slot's range is the mean of its pixels within this many sigma of the nearest "
            "(0 = the nearest pixel: conservative for obstacles, biased short by about two sigma)",
        )
        registration_scan: bool = Field(
            True, description="also emit a pseudo scan for SLAM registration (frame id + '_registration'): "
            "ray-sampled and gated by registration_gate_sigmas, while the obstacle scan keeps slot_sampling and "
            "gate_sigmas; scan-fusion fuses both and SLAM registers the registration one",
        )
        registration_gate_sigmas: float = Field(
            5.0, ge=0, description="gate_sigmas of the registration scan (0 = the nearest pixel on the ray)"
        )

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        self._mount_matrix = self.mount.transform().as_matrix()
        self.last_kept = 0

    def ranges_from_depth(self, image: DepthImage, roll: float, pitch: float) -> np.ndarray:
        k = image.intrinsics
        rotation, translation = level_from_optical(self._mount_matrix, roll, pitch)
        out = np.full(self.layout.count, np.nan, dtype=np.float32)
        registration = np.full(self.layout.count if self.config.registration_scan else 0, np.nan, dtype=np.float32)
        depth = np.ascontiguousarray(image.depth, dtype=np.float32)
        self.last_kept = _project_and_bin(
            depth, float(k.fx), float(k.fy), float(k.cx), float(k.cy), rotation, translation,
            float(image.range_min), float(image.range_max),
            float(self.step_height), float(self.top_height + self.config.top_margin),
            float(self.layout.angle_min), float(self.layout.increment), int(self.layout.count),
            self.config.slot_sampling == "ray",
            float(self.config.depth_sigma[0]), float(self.config.depth_sigma[1]), float(self.config.gate_sigmas), out,
            float(self.config.registration_gate_sigmas), registration,
        )
        self.registration_ranges = registration if self.config.registration_scan else None
        return out


PLUGINS = [PseudoLaserGeometric]
