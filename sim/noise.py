"""Sensor noise models shared by the fake devices and noisy snapshots (all seeded by the caller).

- LIDAR: Gaussian range noise ``sigma = sigma_m + sigma_frac * r`` (RPLIDAR A2: about 1 % of
  range), random dropouts (no return, ``nan``).
- Depth: structured-light axial noise growing with the square of the distance,
  ``sigma(z) = a + b * (z - 0.4)^2`` (Nguyen, Izadi & Lovell 2012, Kinect: a = 1.2 mm,
  b = 1.9 mm/m^2), 1 mm quantisation (the Astra reports uint16 mm), random pixel dropouts.
"""

from __future__ import annotations

import numpy as np
from trenchbot.core.messages import FloatArray


def lidar_noise(
    ranges: FloatArray,
    rng: np.random.Generator,
    *,
    sigma_m: float = 0.005,
    sigma_frac: float = 0.005,
    dropout: float = 0.01,
) -> FloatArray:
    r = np.asarray(ranges, dtype=np.float64)
    noisy = r + rng.standard_normal(r.shape) * (sigma_m + sigma_frac * np.nan_to_num(r, posinf=0.0))
    if dropout > 0:
        noisy[rng.random(r.shape) < dropout] = np.nan
    noisy[~np.isfinite(r)] = np.inf
    return noisy


def depth_noise(
    depth: FloatArray,
    rng: np.random.Generator,
    *,
    sigma_a: float = 0.0012,
    sigma_b: float = 0.0019,
    dropout: float = 0.005,
    quantum: float = 0.001,
) -> FloatArray:
    z = np.asarray(depth, dtype=np.float64)
    finite = np.isfinite(z)
    zf = np.where(finite, z, 0.0)
    noisy = zf + rng.standard_normal(z.shape) * (sigma_a + sigma_b * (zf - 0.4) ** 2)
    if quantum > 0:
        noisy = np.round(noisy / quantum) * quantum
    noisy[~finite] = np.inf
    if dropout > 0:
        noisy[rng.random(z.shape) < dropout] = np.nan
    return noisy
