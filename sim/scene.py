"""The compiled scene: the world's triangle mesh (chunked for culling), blockers, moving obstacles.

:func:`build_scene` turns a :class:`~trenchbot.sim.world.World` into a :class:`Scene`: channels and
terrain raster (``geometry``), one triangle mesh of floor, walls, cover, brackets, cables, obstacles
and water surfaces, sorted into 2 m x 2 m chunks with bounding boxes, and the *blockers*: 2D
footprints with a height range, what the robot collides with and what the ground-truth map marks.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from trenchbot.core.messages import FloatArray
from trenchbot.sim.geometry import DS, Channel, TerrainRaster, build_channels, build_raster
from trenchbot.sim.world import (
    BoxObstacle,
    CylinderObstacle,
    DebrisObstacle,
    DynamicObstacle,
    PipeObstacle,
    World,
)

CHUNK = 2.0  # m
CLIMBABLE = 0.09  # obstacles up to this height also raise the floor, so that the robot tilts over them
FLOOR_STRIDE = 2  # floor mesh every 2 height-field samples (0.10 m)


# --------------------------------------------------------------------------- mesh primitives


def quad(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray) -> list[FloatArray]:
    """Two triangles of the quad a-b-c-d (in order around it)."""
    return [np.array([a, b, c]), np.array([a, c, d])]


def box_triangles(center: FloatArray, half: FloatArray, rot: FloatArray) -> FloatArray:
    """The 12 triangles of an oriented box: ``rot`` columns are its axes (3x3)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = center + (signs * half) @ rot.T
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    out: list[FloatArray] = []
    for a, b, c, d in faces:
        out += quad(corners[a], corners[b], corners[c], corners[d])
    return np.array(out)


def tube_triangles(path: FloatArray, radius: float, sides: int = 6) -> FloatArray:
    """A closed-ended polygonal tube along the 3D polyline ``path`` (M, 3)."""
    tris: list[FloatArray] = []
    rings = []
    for i in range(path.shape[0]):
        a = path[max(i - 1, 0)]
        b = path[min(i + 1, path.shape[0] - 1)]
        t = b - a
        t = t / (np.linalg.norm(t) + 1e-12)
        ref = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(t, ref)
        u /= np.linalg.norm(u)
        v = np.cross(t, u)
        ang = np.arange(sides) * 2 * math.pi / sides
        rings.append(path[i] + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    for i in range(len(rings) - 1):
        r0, r1 = rings[i], rings[i + 1]
        for k in range(sides):
            k2 = (k + 1) % sides
            tris += quad(r0[k], r0[k2], r1[k2], r1[k])
    for ring in (rings[0], rings[-1]):
        c = ring.mean(axis=0)
        for k in range(sides):
            tris.append(np.array([c, ring[k], ring[(k + 1) % sides]]))
    return np.array(tris)


def prism_triangles(center_xy: FloatArray, radius: float, z0: float, z1: float, sides: int = 12) -> FloatArray:
    """An upright cylinder as a ``sides``-gon prism."""
    ang = np.arange(sides) * 2 * math.pi / sides
    ring = np.column_stack((center_xy[0] + radius * np.cos(ang), center_xy[1] + radius * np.sin(ang)))
    tris: list[FloatArray] = []
    for k in range(sides):
        k2 = (k + 1) % sides
        a0 = np.array([*ring[k], z0])
        b0 = np.array([*ring[k2], z0])
        tris += quad(a0, b0, np.array([*ring[k2], z1]), np.array([*ring[k], z1]))
        tris.append(np.array([[center_xy[0], center_xy[1], z1], [*ring[k], z1], [*ring[k2], z1]]))
        tris.append(np.array([[center_xy[0], center_xy[1], z0], [*ring[k2], z0], [*ring[k], z0]]))
    return np.array(tris)


def grid_triangles(verts: FloatArray) -> FloatArray:
    """Triangles of a structured (n, m, 3) vertex grid."""
    a = verts[:-1, :-1]
    b = verts[1:, :-1]
    c = verts[1:, 1:]
    d = verts[:-1, 1:]
    t1 = np.stack((a, b, c), axis=-2).reshape(-1, 3, 3)
    t2 = np.stack((a, c, d), axis=-2).reshape(-1, 3, 3)
    return np.concatenate((t1, t2))


# --------------------------------------------------------------------------- blockers


@dataclass
class Blockers:
    """Oriented rectangles in x/y with a height range above the local floor (m).

    Columns: cx, cy, half_length, half_width, yaw, z_low, z_high (heights above the floor).
    A blocker stops the robot when its height range overlaps (max_step, top_height].
    """

    rects: FloatArray = field(default_factory=lambda: np.zeros((0, 7)))
    labels: list[str] = field(default_factory=list)

    def add(self, cx: float, cy: float, hl: float, hw: float, yaw: float, z_lo: float, z_hi: float, label: str) -> None:
        self.rects = np.vstack((self.rects, [[cx, cy, hl, hw, yaw, z_lo, z_hi]]))
        self.labels.append(label)

    def blocking(self, max_step: float, top_height: float) -> FloatArray:
        r = self.rects
        return r[(r[:, 5] < top_height) & (r[:, 6] > max_step)]


def points_in_rects(px: FloatArray, py: FloatArray, rects: FloatArray) -> np.ndarray:
    """Boolean (P,) mask: which points fall in any of the rectangles."""
    inside = np.zeros(px.shape, dtype=bool)
    for cx, cy, hl, hw, yaw, *_ in rects:
        c, s = math.cos(yaw), math.sin(yaw)
        dx = px - cx
        dy = py - cy
        u = dx * c + dy * s
        v = -dx * s + dy * c
        inside |= (np.abs(u) <= hl) & (np.abs(v) <= hw)
    return inside


# --------------------------------------------------------------------------- moving obstacles


@dataclass
class MovingObstacle:
    spec: DynamicObstacle
    channel: Channel
    template: FloatArray  # triangles in the obstacle's own frame (x along the trench, z up from floor)
    half_length: float
    half_width: float
    height: float

    def place(self, t: float) -> tuple[float, float]:
        """(at, offset) on its channel at time ``t``."""
        sp = self.spec
        tau = max(0.0, t - sp.start_time)
        half = self.channel.half_width - self.half_width - 0.01
        lo, hi = self.half_length + 0.05, self.channel.length - self.half_length - 0.05
        if sp.motion == "crossing":
            span = 2 * half
            if span <= 0 or sp.speed == 0:
                return sp.at, sp.offset
            pos = (sp.offset + half) + abs(sp.speed) * tau
            pos = pos % (2 * span)
            pos = pos if pos <= span else 2 * span - pos
            return sp.at, pos - half
        if sp.motion == "along":
            return float(np.clip(sp.at + sp.speed * tau, lo, hi)), sp.offset
        if sp.motion == "stop":
            travel = sp.stop_at - sp.at
            t_reach = travel / sp.speed if sp.speed != 0 and travel * sp.speed > 0 else math.inf
            if tau < t_reach:
                s = sp.at + sp.speed * tau
            elif tau < t_reach + sp.stop_duration:
                s = sp.stop_at
            else:
                s = sp.stop_at + sp.speed * (tau - t_reach - sp.stop_duration)
            return float(np.clip(s, lo, hi)), sp.offset
        frames = sp.keyframes
        times = np.array([k.t for k in frames])
        return float(np.interp(t, times, [k.at for k in frames])), float(np.interp(t, times, [k.offset for k in frames]))

    def pose(self, t: float) -> tuple[float, float, float, float]:
        """World x, y, floor z and yaw at time ``t``."""
        at, offset = self.place(t)
        x, y = self.channel.to_world(at, offset)
        return x, y, self.channel.floor_at(at, offset), self.channel.heading(at)

    def triangles(self, t: float) -> FloatArray:
        x, y, z, yaw = self.pose(t)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.template @ rot.T + np.array([x, y, z])

    def blocker(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        x, y, _, yaw = self.pose(t)
        return (x, y, self.half_length, self.half_width, yaw, 0.0, self.height)


def _moving(spec: DynamicObstacle, channel: Channel) -> MovingObstacle:
    if spec.type == "cylinder":
        tpl = prism_triangles(np.zeros(2), spec.radius, 0.0, spec.height)
        return MovingObstacle(spec, channel, tpl, spec.radius, spec.radius, spec.height)
    length, width, height = spec.size
    tpl = box_triangles(np.array([0.0, 0.0, height / 2]), np.array([length / 2, width / 2, height / 2]), np.eye(3))
    return MovingObstacle(spec, channel, tpl, length / 2, width / 2, height)


# --------------------------------------------------------------------------- the scene


@dataclass
class Scene:
    world: World
    channels: list[Channel]
    raster: TerrainRaster
    triangles: FloatArray  # (N, 3, 3), sorted by chunk
    chunk_ranges: np.ndarray  # (K, 2) int64
    chunk_lo: FloatArray  # (K, 3) bounding boxes
    chunk_hi: FloatArray
    blockers: Blockers
    moving: list[MovingObstacle]
    hot_spots: FloatArray  # (H, 5): x, y, z, peak_c, radius

    # ------------------------------------------------------------------ culling

    def chunks_near(self, center: FloatArray, radius: float, forward: FloatArray | None = None) -> np.ndarray:
        """Index ranges of the chunks within ``radius`` of ``center`` (and, with ``forward``,
        not entirely behind the plane through ``center`` normal to it)."""
        closest = np.clip(center, self.chunk_lo, self.chunk_hi)
        keep = np.sum((closest - center) ** 2, axis=1) <= radius * radius
        if forward is not None:
            corners_max = np.where(forward > 0, self.chunk_hi, self.chunk_lo)
            keep &= (corners_max - center) @ forward > -0.05
        return np.ascontiguousarray(self.chunk_ranges[keep])

    def moving_triangles(self, t: float) -> FloatArray:
        if not self.moving:
            return np.zeros((0, 3, 3))
        return np.concatenate([m.triangles(t) for m in self.moving])

    def blockers_at(self, t: float, max_step: float, top_height: float) -> FloatArray:
        static = self.blockers.blocking(max_step, top_height)
        if not self.moving:
            return static
        moving = np.array([m.blocker(t) for m in self.moving])
        moving = moving[(moving[:, 5] < top_height) & (moving[:, 6] > max_step)]
        return np.vstack((static, moving))

    @property
    def main(self) -> Channel:
        return self.channels[0]

    def start_pose(self) -> tuple[float, float, float]:
        at, offset, heading_deg = self.world.start
        x, y = self.main.to_world(at, offset)
        return x, y, self.main.heading(at) + math.radians(heading_deg)


def _up(z: float) -> FloatArray:
    return np.array([0.0, 0.0, z])


def _frame3(channel: Channel, s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    p, t, n = channel.frame_at(s)
    return np.array([p[0], p[1], 0.0]), np.array([t[0], t[1], 0.0]), np.array([n[0], n[1], 0.0])


def _openings(world: World, channel: Channel) -> dict[str, list[tuple[float, float]]]:
    out: dict[str, list[tuple[float, float]]] = {"left": [], "right": []}
    if channel.index == 0:
        for j in world.trench.junctions:
            out[j.side].append((j.at - j.width / 2, j.at + j.width / 2))
    return out


def _in_openings(s0: float, s1: float, spans: list[tuple[float, float]]) -> bool:
    return any(s1 > a and s0 < b for a, b in spans)


def build_scene(world: World, raster_resolution: float = 0.05) -> Scene:
    channels = build_channels(world)
    raster = build_raster(world, channels, raster_resolution)
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, 0x0B57]))
    parts: list[FloatArray] = []
    blockers = Blockers()
    depth = world.trench.depth
    for c in channels:
        # floor: every FLOOR_STRIDE-th sample of the height field (the physics uses all of them)
        si = np.unique(np.r_[np.arange(0, c.s.size, FLOOR_STRIDE), c.s.size - 1])
        di = np.unique(np.r_[np.arange(0, c.d.size, FLOOR_STRIDE), c.d.size - 1])
        verts = np.zeros((si.size, di.size, 3))
        verts[..., :2] = c.points[si, None, :] + c.d[None, di, None] * c.normals[si, None, :]
        verts[..., 2] = c.heights[np.ix_(si, di)]
        parts.append(grid_triangles(verts))
        # walls and cover, in segments of up to 5 samples, split at openings
        openings = _openings(world, c)
        floor_low = float(c.heights.min()) - 0.2
        bounds = sorted({*np.arange(0, c.s.size, 5).tolist(), c.s.size - 1})
        for side, sign in (("left", 1.0), ("right", -1.0)):
            cuts = {c.s[i] for i in bounds}
            for a, b in openings[side]:
                cuts |= {a, b}
            cuts_sorted = sorted(x for x in cuts if 0 <= x <= c.length)
            for s0, s1 in itertools.pairwise(cuts_sorted):
                if s1 - s0 < 1e-6 or _in_openings(s0, s1, openings[side]):
                    continue
                p0, _, n0 = _frame3(c, s0)
                p1, _, n1 = _frame3(c, s1)
                top0 = c.base_at(s0) + depth
                top1 = c.base_at(s1) + depth
                w0 = p0 + sign * c.half_width * n0
                w1 = p1 + sign * c.half_width * n1
                parts.append(np.array(quad(
                    w0 + _up(floor_low), w1 + _up(floor_low), w1 + _up(top1), w0 + _up(top0)
                )))
        for i0, i1 in itertools.pairwise(bounds):
            p0, _, n0 = _frame3(c, c.s[i0])
            p1, _, n1 = _frame3(c, c.s[i1])
            h = c.half_width
            t0 = c.base[i0] + depth
            t1 = c.base[i1] + depth
            parts.append(np.array(quad(
                p0 - h * n0 + _up(t0), p1 - h * n1 + _up(t1), p1 + h * n1 + _up(t1), p0 + h * n0 + _up(t0)
            )))
        if world.trench.end_walls:
            ends = [c.length] if c.open_start else [0.0, c.length]
            for s_end in ends:
                p, _, n = _frame3(c, s_end)
                top = c.base_at(s_end) + depth
                h = c.half_width + 0.01
                parts.append(np.array(quad(
                    p - h * n + _up(floor_low), p + h * n + _up(floor_low), p + h * n + _up(top), p - h * n + _up(top)
                )))
        # water surfaces
        finite = np.isfinite(c.water_surface)
        if finite.any():
            idx = np.nonzero(finite)[0]
            groups = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
            for g in groups:
                if g.size < 2:
                    continue
                wv = np.zeros((g.size, 2, 3))
                wv[:, 0, :2] = c.points[g] - c.half_width * c.normals[g]
                wv[:, 1, :2] = c.points[g] + c.half_width * c.normals[g]
                wv[:, :, 2] = c.water_surface[g][:, None]
                parts.append(grid_triangles(wv))

    # brackets and the cables they carry
    b = world.brackets
    if b.enabled:
        sides = {"both": (("left", 1.0), ("right", -1.0)), "left": (("left", 1.0),), "right": (("right", -1.0),)}[b.sides]
        for ci in b.channels:
            c = channels[ci]
            openings = _openings(world, c)
            positions = np.arange(b.start, c.length - 0.05, b.spacing)
            for side, sign in sides:
                placed = [s for s in positions if not _in_openings(s - 0.1, s + 0.1, openings[side])]
                for s in placed:
                    p, t, n = _frame3(c, s)
                    base = c.base_at(s)
                    rot = np.column_stack((t, sign * n, [0.0, 0.0, 1.0]))
                    upright_c = p + sign * (c.half_width - 0.015) * n
                    z_lo_up = min(b.heights) - 0.1
                    z_hi_up = max(b.heights) + 0.1
                    parts.append(box_triangles(
                        upright_c + _up(base + (z_lo_up + z_hi_up) / 2), np.array([0.03, 0.015, (z_hi_up - z_lo_up) / 2]), rot
                    ))
                    blockers.add(*upright_c[:2], 0.03, 0.015, math.atan2(t[1], t[0]), z_lo_up, z_hi_up, "bracket upright")
                    for h in b.heights:
                        arm_c = p + sign * (c.half_width - b.depth / 2) * n
                        parts.append(box_triangles(
                            arm_c + _up(base + h), np.array([b.thickness / 2, b.depth / 2, b.thickness / 2]), rot
                        ))
                        top = h + b.thickness / 2 + (b.cable_diameter if b.cables_per_arm else 0.0)
                        blockers.add(*arm_c[:2], b.thickness / 2, b.depth / 2, math.atan2(t[1], t[0]),
                                     h - b.thickness / 2, top, "bracket arm")
                if not placed or b.cables_per_arm == 0:
                    continue
                # cables along the wall, resting on the arms, between the first and the last bracket
                s_lo, s_hi = placed[0], placed[-1]
                if s_hi - s_lo < 0.1:
                    continue
                runs = [(s_lo, s_hi)]
                for a_, b_ in openings[side]:
                    runs = [piece for r0, r1 in runs for piece in ((r0, min(r1, a_ - 0.1)), (max(r0, b_ + 0.1), r1)) if piece[1] - piece[0] > 0.1]
                r = b.cable_diameter / 2
                for h in b.heights:
                    for q in range(b.cables_per_arm):
                        off = c.half_width - (q + 0.5) * b.depth / b.cables_per_arm
                        for r0, r1 in runs:
                            seg = 0.5 if c.index == 0 and world.trench.sections and any(
                                sec.type == "bend" for sec in world.trench.sections) else 1.0
                            ss = np.linspace(r0, r1, max(2, int((r1 - r0) / seg) + 1))
                            path = np.array([
                                [*c.to_world(si, sign * off), c.base_at(si) + h + b.thickness / 2 + r] for si in ss
                            ])
                            parts.append(tube_triangles(path, r))

    # hanging cables
    for i, hc in enumerate(world.hanging_cables):
        c = channels[hc.channel]
        base = c.floor_at(hc.at, 0.0) if hc.direction == "across" else c.floor_at(hc.at, hc.offset)
        if hc.direction == "across":
            dd = np.linspace(-c.half_width, c.half_width, 17)
            path = np.array([[*c.to_world(hc.at, di), base + hc.height + hc.sag * (2 * di / c.width) ** 2] for di in dd])
        else:
            ss = np.linspace(hc.at - hc.span / 2, hc.at + hc.span / 2, 17)
            path = np.array([[*c.to_world(si, hc.offset), base + hc.height + hc.sag * (2 * (si - hc.at) / hc.span) ** 2] for si in ss])
        r = hc.diameter / 2
        parts.append(tube_triangles(path, r))
        for a, bb in itertools.pairwise(path):
            mid = (a + bb) / 2
            seg = bb[:2] - a[:2]
            blockers.add(mid[0], mid[1], np.linalg.norm(seg) / 2 + r, r, math.atan2(seg[1], seg[0]),
                         min(a[2], bb[2]) - base - r, max(a[2], bb[2]) - base + r, f"hanging cable {i}")

    # static obstacles
    low: list[tuple[float, float, float, float, float, float]] = []  # climbable things become floor
    for i, ob in enumerate(world.obstacles):
        c = channels[ob.channel]
        x, y = c.to_world(ob.at, ob.offset)
        floor = c.floor_at(ob.at, ob.offset)
        yaw = c.heading(ob.at) + math.radians(ob.yaw_deg)
        cy_, sy_ = math.cos(yaw), math.sin(yaw)
        rot = np.array([[cy_, -sy_, 0.0], [sy_, cy_, 0.0], [0.0, 0.0, 1.0]])
        label = f"obstacle {i} ({ob.type})"
        if isinstance(ob, BoxObstacle):
            length, width, height = ob.size
            parts.append(box_triangles(np.array([x, y, floor + height / 2 - 0.01]), np.array([length / 2, width / 2, height / 2]), rot))
            blockers.add(x, y, length / 2, width / 2, yaw, 0.0, height, label)
            if height <= CLIMBABLE:
                low.append((x, y, length / 2, width / 2, yaw, height))
        elif isinstance(ob, CylinderObstacle):
            parts.append(prism_triangles(np.array([x, y]), ob.radius, floor - 0.01, floor + ob.height))
            blockers.add(x, y, ob.radius, ob.radius, 0.0, 0.0, ob.height, label)
            if ob.height <= CLIMBABLE:
                low.append((x, y, ob.radius * 0.9, ob.radius * 0.9, 0.0, ob.height))
        elif isinstance(ob, PipeObstacle):
            r = ob.diameter / 2
            axis = np.array([cy_, sy_, 0.0])
            zc = floor + ob.elevation + r
            path = np.array([[x, y, zc] - axis * ob.length / 2, [x, y, zc] + axis * ob.length / 2])
            parts.append(tube_triangles(path, r, sides=10))
            blockers.add(x, y, ob.length / 2, r, yaw, ob.elevation, ob.elevation + 2 * r, label)
            if ob.elevation == 0 and 2 * r <= CLIMBABLE:
                low.append((x, y, ob.length / 2, r * 0.7, yaw, 2 * r))
        elif isinstance(ob, DebrisObstacle):
            for k in range(ob.count):
                rad = ob.radius * math.sqrt(rng.uniform())
                ang = rng.uniform(0, 2 * math.pi)
                sx = x + rad * math.cos(ang)
                sy = y + rad * math.sin(ang)
                dims = ob.size * rng.uniform(0.4, 1.0, 3)
                syaw = rng.uniform(0, math.pi)
                cs, sn = math.cos(syaw), math.sin(syaw)
                srot = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
                parts.append(box_triangles(np.array([sx, sy, floor + dims[2] / 2 - 0.01]), dims / 2, srot))
                blockers.add(sx, sy, dims[0] / 2, dims[1] / 2, syaw, 0.0, dims[2], f"{label} stone {k}")
                if dims[2] <= CLIMBABLE:
                    low.append((sx, sy, dims[0] / 2, dims[1] / 2, syaw, dims[2]))

    # climbable obstacles raise the floor under them, so that the robot tilts over them
    if low:
        rs = raster.resolution
        ny, nx = raster.height.shape
        for cx, cy, hl, hw, yaw, height in low:
            ext = math.hypot(hl, hw)
            c0 = max(0, int((cx - ext - raster.origin[0]) / rs))
            c1 = min(nx - 1, int((cx + ext - raster.origin[0]) / rs) + 1)
            r0 = max(0, int((cy - ext - raster.origin[1]) / rs))
            r1 = min(ny - 1, int((cy + ext - raster.origin[1]) / rs) + 1)
            if c1 < c0 or r1 < r0:
                continue
            gx, gy = np.meshgrid(raster.origin[0] + np.arange(c0, c1 + 1) * rs, raster.origin[1] + np.arange(r0, r1 + 1) * rs)
            inside = points_in_rects(gx, gy, np.array([[cx, cy, hl, hw, yaw, 0, 0]]))
            sub = raster.height[r0 : r1 + 1, c0 : c1 + 1]
            floor = np.nanmin(np.where(inside, sub, np.inf)) if inside.any() else 0.0
            raster.height[r0 : r1 + 1, c0 : c1 + 1] = np.where(inside, np.maximum(sub, floor + height), sub)
        raster.__post_init__()

    moving = [_moving(spec, channels[spec.channel]) for spec in world.dynamic_obstacles]

    hot = []
    for spot in world.temperature.hot_spots:
        c = channels[spot.channel]
        sign = 1.0 if spot.side == "left" else -1.0
        x, y = c.to_world(spot.at, sign * (c.half_width - 0.1))
        hot.append((x, y, c.base_at(spot.at) + spot.height, spot.peak_c, spot.radius))
    hot_spots = np.array(hot, dtype=float).reshape(-1, 5)

    tris = np.concatenate(parts).astype(np.float64)
    tris, ranges, lo, hi = _chunk(tris)
    return Scene(world, channels, raster, tris, ranges, lo, hi, blockers, moving, hot_spots)


def _chunk(tris: FloatArray) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
    centroid = tris.mean(axis=1)
    keys = np.floor(centroid[:, :2] / CHUNK).astype(np.int64)
    kx = keys[:, 0] - keys[:, 0].min()
    ky = keys[:, 1] - keys[:, 1].min()
    key = kx * (ky.max() + 1) + ky
    order = np.argsort(key, kind="stable")
    tris = np.ascontiguousarray(tris[order])
    key = key[order]
    starts = np.concatenate(([0], np.nonzero(np.diff(key))[0] + 1))
    ends = np.concatenate((starts[1:], [key.size]))
    ranges = np.column_stack((starts, ends)).astype(np.int64)
    lo = np.array([tris[a:b].reshape(-1, 3).min(axis=0) for a, b in ranges])
    hi = np.array([tris[a:b].reshape(-1, 3).max(axis=0) for a, b in ranges])
    return tris, ranges, lo, hi


__all__ = ["DS", "Blockers", "MovingObstacle", "Scene", "build_scene", "points_in_rects"]
