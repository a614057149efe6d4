"""Test-only devices: an environment field measured from the loopback chassis pose.

Not the simulator's ``fake-env`` (that one samples the world's fields); these give the inspection
tests a field with known answers that needs nothing but the loopback corridor along +x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import Field
from trenchbot.core.kinds import Device
from trenchbot.core.messages import (
    GAS_UNITS,
    CameraIntrinsics,
    DepthImage,
    GasReading,
    GasSpecies,
    Header,
    HumidityReading,
    Image,
    Message,
    TemperatureReading,
    WaterLevelReading,
)
from trenchbot.core.plugin import PluginConfig
from trenchbot.plugins.sensors.loopback import LoopbackChassis


class FieldEnv(Device):
    """Gas, temperature, humidity, water and a small IR image from fields along x (tests only)."""

    name: ClassVar[str] = "test-field-env"

    class Config(PluginConfig):
        chassis: str = "chassis"
        rate_hz: float = Field(5.0, gt=0)
        ir_rate_hz: float = Field(2.0, gt=0)
        # (species, x, peak, spread): Gaussian along x added to the background
        gas: list[tuple[str, float, float, float]] = Field(default_factory=list)
        hot_spots: list[tuple[float, float, float]] = Field(default_factory=list)  # (x, peak K, radius)
        water: list[tuple[float, float, float]] = Field(default_factory=list)  # (start x, end x, depth)
        ambient_c: float = 18.0
        humidity: float = 70.0
        noise: float = Field(0.0, ge=0)
        gas_off_after_s: float | None = Field(None, description="the gas sources vanish at this time (ventilation)")
        depth: bool = Field(False, description="also a small depth image with the IR frames")

    config: Config

    def on_configure(self) -> None:
        self.rng = self.context.rng(self.instance_id)
        self._next = 0.0
        self._next_ir = 0.0

    def x(self) -> float:
        return self.context.instance(self.config.chassis, LoopbackChassis).pose.x

    def gas_at(self, x: float, t: float = 0.0) -> dict[GasSpecies, float]:
        values = {GasSpecies.CH4: 0.0, GasSpecies.CO: 0.0, GasSpecies.H2S: 0.0, GasSpecies.O2: 20.9}
        off = self.config.gas_off_after_s
        for species, at, peak, spread in ([] if off is not None and t >= off else self.config.gas):
            values[GasSpecies(species)] += peak * math.exp(-0.5 * ((x - at) / spread) ** 2)
        return values

    def water_at(self, x: float) -> float:
        return max((d for a, b, d in self.config.water if a <= x <= b), default=0.0)

    def hot_at(self, x: float) -> float:
        return sum(p * math.exp(-0.5 * ((x - at) / r) ** 2) for at, p, r in self.config.hot_spots)

    def read(self, until: float) -> Sequence[Message]:
        out: list[Message] = []
        x = self.x()
        while self._next <= until + 1e-12:
            h = Header(self._next, "env")
            n = self.config.noise
            for species, value in self.gas_at(x, self._next).items():
                noisy = value + (float(self.rng.normal(0, n)) if n else 0.0)
                out.append(GasReading(h, species, noisy, GAS_UNITS[species]))
            out.append(TemperatureReading(h, self.config.ambient_c))
            out.append(HumidityReading(h, self.config.humidity))
            out.append(WaterLevelReading(h, self.water_at(x)))
            self._next += 1.0 / self.config.rate_hz
        while self._next_ir <= until + 1e-12:
            img = np.full((12, 16), self.config.ambient_c + 1.0, dtype=np.float32)
            img[3:5, 1:3] += self.hot_at(x)  # up and to the left: a spot on the left wall ~1.3 m ahead
            out.append(Image(Header(self._next_ir, "ir"), img, "32FC1"))
            rgb = np.zeros((12, 16, 3), dtype=np.uint8)
            rgb[..., 1] = 120
            out.append(Image(Header(self._next_ir, "hd"), rgb, "rgb8"))
            if self.config.depth:
                k = CameraIntrinsics.from_fov(16, 12, 58.0, 45.0)
                depth = np.full((12, 16), 2.0, dtype=np.float32)
                out.append(DepthImage(Header(self._next_ir, "camera_depth"), depth, k))
            self._next_ir += 1.0 / self.config.ir_rate_hz
        out.sort(key=lambda m: m.header.stamp)
        return out


PLUGINS = [FieldEnv]
