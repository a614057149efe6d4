"""The paper's path tracker: incremental PID on the two track speeds (electronic differential steering).

The steering error ``e`` is the bearing, in the robot frame, of the point ``lookahead`` metres
ahead along the path from the robot's projection on it: it combines the heading error and the
cross-track error (``e ~ heading error + cross_track / lookahead``). The controlled quantity is the
difference of the track speeds ``u = right - left``, updated in velocity (incremental) form::

    du_k = Kp (e_k - e_{k-1}) + Ki dt e_k + Kd / dt (e_k - 2 e_{k-1} + e_{k-2})
    u_k  = clip(u_{k-1} + du_k, +-u_max)

so each track speed changes by -du/2 and +du/2 per cycle around the common cruise speed: no
integrator windup (the increment form saturates its output) and a bumpless start. The gains are in
m/s of speed difference per radian. While ``|e|`` exceeds ``rotate_threshold_deg`` the robot turns on
the spot at its full turn rate, outside the PID, which restarts once the look-ahead point is ahead.
"""

from __future__ import annotations

import math
from typing import ClassVar

from pydantic import Field
from trenchbot.core.kinds import ControlInput
from trenchbot.plugins.controllers.geometry import PathCursor, Projection
from trenchbot.plugins.controllers.tracking import PathTracker, TrackerConfig


class PidTracker(PathTracker):
    """Incremental PID on the two track speeds, steering at a look-ahead point of the path (the paper's tracker)."""

    name: ClassVar[str] = "pid-tracker"

    class Config(TrackerConfig):
        kp: float = Field(0.5, ge=0, description="m/s of track-speed difference per rad")
        ki: float = Field(0.05, ge=0, description="m/s per rad per s")
        kd: float = Field(0.02, ge=0, description="m/s per rad/s")
        lookahead: float = Field(0.4, gt=0, description="m ahead along the path")
        dt: float = Field(0.1, gt=0, description="control period, s")

    config: Config

    def on_configure(self) -> None:
        super().on_configure()
        self.reset_state()

    def reset_state(self) -> None:
        self.u = 0.0  # right - left track speed, m/s
        self.errors = [0.0, 0.0]  # e_{k-1}, e_{k-2}
        self._primed = False

    @property
    def track_speeds(self) -> tuple[float, float]:
        """(left, right) differential part of the last command, m/s."""
        return -self.u / 2.0, self.u / 2.0

    def steer(self, inputs: ControlInput, cursor: PathCursor, proj: Projection, speed: float) -> tuple[float, float]:
        c = self.config
        target = cursor.point_at(proj.s + c.lookahead)
        e = self.bearing_to(inputs.pose, target)
        if abs(e) > math.radians(c.rotate_threshold_deg):
            # on the spot at the full turn rate; the PID starts afresh (bumpless) once the path is ahead.
            # Through the PID, the speed difference saturated at the start of a large turn and its
            # incremental form then ran the turn down to nothing short of the threshold.
            self.reset_state()
            w = math.copysign(self.limits.max_angular, e)
            self.u = w * self.limits.track_width  # what track_speeds reports; priming overwrites it
            return 0.0, w
        u_max = self.limits.max_angular * self.limits.track_width
        if not self._primed:  # first cycle on a path: start from the positional form, no derivative kick
            self.errors = [e, e]
            self._primed = True
            du = c.kp * e - self.u
        else:
            e1, e2 = self.errors
            du = c.kp * (e - e1) + c.ki * c.dt * e + c.kd / c.dt * (e - 2.0 * e1 + e2)
        e1 = self.errors[0]
        self.u = min(max(self.u + du, -u_max), u_max)
        self.errors = [e, e1]
        w = self.u / self.limits.track_width
        return speed * max(0.0, math.cos(e)), w


PLUGINS = [PidTracker]
