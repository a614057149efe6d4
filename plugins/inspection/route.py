"""The inspection route: a polyline in the map frame and its chainage (distance along the trench).

Chainage is the surveyor's measure: the arc length along the route of a point's projection onto
it. Points before the start or past the end are extrapolated along the first / last segment, so a
robot that overshoots reads a chainage past the end (or a negative one) instead of a clamped value.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np
import yaml
from trenchbot.core.errors import ConfigError
from trenchbot.core.messages import FloatArray, Header, Path


@dataclass
class Route:
    """A polyline of at least two distinct points (map frame, metres).

    ``start_chainage`` is the trench chainage of the first point (the robot rarely starts at the
    trench's zero): every chainage in and out of this class is trench chainage.
    """

    points: FloatArray
    start_chainage: float = 0.0

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ConfigError(f"a route needs at least two [x, y] points, got shape {pts.shape}", key_path="route")
        if not np.all(np.isfinite(pts)):
            raise ConfigError("route points must be finite numbers", key_path="route")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(seg < 1e-9):
            raise ConfigError("route has two equal consecutive points", key_path="route")
        self.points = pts
        self._seg_len = seg
        self._cum = np.concatenate(([0.0], np.cumsum(seg)))
        self._dirs = np.diff(pts, axis=0) / seg[:, None]

    @classmethod
    def straight(
        cls, length_m: float, start: Sequence[float] = (0.0, 0.0), heading_rad: float = 0.0, start_chainage: float = 0.0
    ) -> Route:
        x0, y0 = float(start[0]), float(start[1])
        end = [x0 + length_m * np.cos(heading_rad), y0 + length_m * np.sin(heading_rad)]
        return cls(np.array([[x0, y0], end]), start_chainage)

    @classmethod
    def from_file(cls, path: str | FilePath) -> Route:
        """A YAML file with ``points: [[x, y], ...]`` (map frame) and optional ``start_chainage``."""
        p = FilePath(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read route file: {exc.strerror}", source=str(p)) from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"not UTF-8 text: byte {exc.start}", source=str(p)) from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"invalid YAML: {exc}", source=str(p)) from None
        if not isinstance(data, dict) or "points" not in data:
            raise ConfigError("a route file is a mapping with 'points: [[x, y], ...]'", source=str(p))
        try:
            return cls(np.asarray(data["points"], dtype=np.float64), float(data.get("start_chainage", 0.0)))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"points: {exc}", source=str(p), key_path="points") from None

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    @property
    def end_chainage(self) -> float:
        return self.start_chainage + self.length

    def chainage(self, x: float, y: float) -> float:
        """Chainage of the projection of (x, y) onto the route (nearest segment)."""
        return float(self.chainages(np.array([[x, y]]))[0])

    def chainages(self, xy: FloatArray) -> FloatArray:
        """Vectorised :meth:`chainage` for an (N, 2) array."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        rel = xy[:, None, :] - self.points[None, :-1, :]  # N x S x 2
        t = np.einsum("nsk,sk->ns", rel, self._dirs)  # along each segment
        n_seg = len(self._seg_len)
        lo = np.zeros(n_seg)
        hi = self._seg_len.copy()
        lo[0] = -np.inf  # extrapolate before the start
        hi[-1] = np.inf  # and past the end
        tc = np.clip(t, lo, hi)
        foot = self.points[None, :-1, :] + tc[..., None] * self._dirs[None, :, :]
        dist = np.linalg.norm(xy[:, None, :] - foot, axis=2)
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(xy))
        return self.start_chainage + self._cum[best] + tc[rows, best]

    def point_at(self, chainage: float) -> FloatArray:
        """The route point at ``chainage`` (extrapolated beyond the ends)."""
        chainage -= self.start_chainage
        i = int(np.clip(np.searchsorted(self._cum, chainage, side="right") - 1, 0, len(self._seg_len) - 1))
        return self.points[i] + (chainage - self._cum[i]) * self._dirs[i]

    def heading_at(self, chainage: float) -> float:
        chainage -= self.start_chainage
        i = int(np.clip(np.searchsorted(self._cum, chainage, side="right") - 1, 0, len(self._seg_len) - 1))
        return float(np.arctan2(self._dirs[i, 1], self._dirs[i, 0]))

    def between(self, c_from: float, c_to: float, step: float = 0.25) -> FloatArray:
        """Points of the route from chainage ``c_from`` to ``c_to`` (either direction), every ``step``."""
        n = max(2, int(np.ceil(abs(c_to - c_from) / step)) + 1)
        cs = np.linspace(c_from, c_to, n)
        inner = [c + self.start_chainage for c in self._cum[1:-1] if min(c_from, c_to) < c + self.start_chainage < max(c_from, c_to)]
        if inner:
            cs = np.array(sorted({*cs.tolist(), *inner}, reverse=c_to < c_from))
        return np.array([self.point_at(c) for c in cs])

    def path(self, c_from: float, c_to: float, stamp: float = 0.0, step: float = 0.25) -> Path:
        return Path(Header(stamp, "map"), self.between(c_from, c_to, step))
