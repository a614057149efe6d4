"""Pure pursuit (Coulter 1992), the baseline tracker: steer on the arc through a look-ahead point.

The look-ahead distance grows with speed, ``ld = clip(gain * v, min, max)``; the arc's curvature
is ``2 sin(alpha) / ld`` for the point's bearing ``alpha``, so ``w = v * curvature``. When the
angular limit binds, the speed is lowered to keep the curvature (the arc) rather than the speed.
"""

from __future__ import annotations

import math
from typing import ClassVar

from pydantic import Field, model_validator
from trenchbot.core.kinds import ControlInput
from trenchbot.plugins.controllers.geometry import PathCursor, Projection
from trenchbot.plugins.controllers.tracking import PathTracker, TrackerConfig


class PurePursuit(PathTracker):
    """Pure pursuit: follow the arc through a speed-scaled look-ahead point on the path (baseline tracker)."""

    name: ClassVar[str] = "pure-pursuit"

    class Config(TrackerConfig):
        lookahead_gain: float = Field(1.5, ge=0, description="look-ahead per m/s of speed, s")
        min_lookahead: float = Field(0.3, gt=0, description="m")
        max_lookahead: float = Field(1.0, gt=0, description="m")

        @model_validator(mode="after")
        def _bounds(self) -> PurePursuit.Config:
            if self.min_lookahead > self.max_lookahead:
                raise ValueError("min_lookahead must not exceed max_lookahead")
            return self

    config: Config

    def lookahead(self, speed: float) -> float:
        c = self.config
        return min(max(c.lookahead_gain * speed, c.min_lookahead), c.max_lookahead)

    def steer(self, inputs: ControlInput, cursor: PathCursor, proj: Projection, speed: float) -> tuple[float, float]:
        ld = self.lookahead(speed)
        target = cursor.point_at(proj.s + ld)
        alpha = self.bearing_to(inputs.pose, target)
        if abs(alpha) > math.radians(self.config.rotate_threshold_deg):
            return 0.0, math.copysign(self.limits.max_angular, alpha)
        distance = max(math.hypot(target[0] - inputs.pose.x, target[1] - inputs.pose.y), 1e-6)
        curvature = 2.0 * math.sin(alpha) / distance
        w = speed * curvature
        if abs(w) > self.limits.max_angular:
            speed = self.limits.max_angular / abs(curvature)
            w = math.copysign(self.limits.max_angular, curvature)
        return speed, w


PLUGINS = [PurePursuit]
