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


class NoiseTable:
    """Pre-drawn standard normal and uniform samples, served as contiguous slices from random
    offsets: drawing 76,800 normals per depth frame costs ~1.5 ms, a slice costs nothing.
    Within a frame the samples are independent; across frames they are shifted copies of one
    long seeded sequence (2^21 samples), which no consumer of a depth image can notice."""

    def __init__(self, rng: np.random.Generator, size: int = 1 << 21) -> None:
        self.rng = rng
        self.size = size
        self._normal = rng.standard_normal(size, dtype=np.float32)
        self._uniform = rng.random(size, dtype=np.float32)

    def _slice(self, table: np.ndarray, n: int) -> np.ndarray:
        if n > self.size:
            raise ValueError(f"noise table of {self.size} samples cannot serve {n}")
        start = int(self.rng.integers(0, self.size - n + 1))
        return table[start : start + n]

    def normal(self, n: int) -> np.ndarray:
        return self._slice(self._normal, n)

    def uniform(self, n: int) -> np.ndarray:
        return self._slice(self._uniform, n)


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
    table: NoiseTable | None = None,
) -> FloatArray:
    z = np.asarray(depth, dtype=np.float32)
    finite = np.isfinite(z)
    zf = z[finite]
    noise = table.normal(zf.size) if table is not None else rng.standard_normal(zf.size, dtype=np.float32)
    noisy_f = zf + noise * (np.float32(sigma_a) + np.float32(sigma_b) * (zf - np.float32(0.4)) ** 2)
    if quantum > 0:
        noisy_f = np.round(noisy_f * np.float32(1.0 / quantum)) * np.float32(quantum)
    noisy = np.full(z.shape, np.inf, dtype=np.float32)
    noisy[finite] = noisy_f
    if dropout > 0:
        u = table.uniform(z.size).reshape(z.shape) if table is not None else rng.random(z.shape, dtype=np.float32)
        noisy[u < dropout] = np.nan
    return noisy
