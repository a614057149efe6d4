"""Ray casting against the 3D triangle mesh of the world (numba kernels).

Two exact renderers of one mesh:

- :func:`render_depth`: a pinhole camera. A z-buffer rasteriser: for every pixel centre it keeps
  the nearest triangle along that pixel's ray, which is what casting one ray per pixel gives,
  at a fraction of the cost (triangles are clipped at the near plane, depth is interpolated
  perspective-correctly as 1/z).
- :func:`cast_plane`: a planar scanner (the LIDAR). Each triangle is cut by the (possibly tilted)
  scan plane; the cut segment is swept in angle, and each beam it covers gets the exact
  ray/segment distance. A beam in the plane hits a triangle exactly when it hits that segment,
  so this is ray casting in 3D, not against a 2D slice of the world.

Triangles are an (N, 3, 3) float64 array; ``ranges`` is an (K, 2) int64 array of [start, end)
index ranges into it (the chunks that survived culling).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, fastmath=True)
def _raster_triangle(
    ax: float, ay: float, az: float,
    bx: float, by: float, bz: float,
    cx_: float, cy_: float, cz: float,
    fx: float, fy: float, cx: float, cy: float,
    inv_depth: np.ndarray, ids: np.ndarray, tri_id: int, write_ids: bool,
) -> None:
    """Scan-convert one camera-frame triangle (all z >= near): per row, the exact pixel span
    where the three barycentric weights are >= 0, then 1/z stepped linearly along the span."""
    h, w = inv_depth.shape
    ua = fx * ax / az + cx
    va = fy * ay / az + cy
    ub = fx * bx / bz + cx
    vb = fy * by / bz + cy
    uc = fx * cx_ / cz + cx
    vc = fy * cy_ / cz + cy
    area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
    if abs(area) < 1e-12:
        return
    umin = min(ua, ub, uc)
    umax = max(ua, ub, uc)
    vmin = min(va, vb, vc)
    vmax = max(va, vb, vc)
    if umax < 0 or vmax < 0 or umin > w - 1 or vmin > h - 1:
        return
    i_lo = max(0, int(math.ceil(umin)))  # noqa: RUF046 - numba
    i_hi = min(w - 1, int(math.floor(umax)))  # noqa: RUF046 - numba
    j0 = max(0, int(math.ceil(vmin)))  # noqa: RUF046 - numba
    j1 = min(h - 1, int(math.floor(vmax)))  # noqa: RUF046 - numba
    inv_area = 1.0 / area
    iza = 1.0 / az
    izb = 1.0 / bz
    izc = 1.0 / cz
    eps = -1e-7
    a0 = (vb - vc) * inv_area
    a1 = (vc - va) * inv_area
    a2 = -a0 - a1
    cz_step = a0 * iza + a1 * izb + a2 * izc
    for j in range(j0, j1 + 1):
        py = float(j)
        b0 = (ub * (vc - py) - uc * (vb - py)) * inv_area
        b1 = (uc * (va - py) - ua * (vc - py)) * inv_area
        b2 = 1.0 - b0 - b1
        lo = float(i_lo)
        hi = float(i_hi)
        if a0 > 1e-15:
            lo = max(lo, (eps - b0) / a0)
        elif a0 < -1e-15:
            hi = min(hi, (eps - b0) / a0)
        elif b0 < eps:
            continue
        if a1 > 1e-15:
            lo = max(lo, (eps - b1) / a1)
        elif a1 < -1e-15:
            hi = min(hi, (eps - b1) / a1)
        elif b1 < eps:
            continue
        if a2 > 1e-15:
            lo = max(lo, (eps - b2) / a2)
        elif a2 < -1e-15:
            hi = min(hi, (eps - b2) / a2)
        elif b2 < eps:
            continue
        if hi < lo:
            continue
        i0 = int(math.ceil(lo))  # noqa: RUF046 - numba
        i1 = int(math.floor(hi))  # noqa: RUF046 - numba
        if i0 > i1:
            continue
        px = float(i0)
        iz = (a0 * px + b0) * iza + (a1 * px + b1) * izb + (a2 * px + b2) * izc
        for i in range(i0, i1 + 1):
            if iz > inv_depth[j, i]:
                inv_depth[j, i] = iz
                if write_ids:
                    ids[j, i] = tri_id
            iz += cz_step


@numba.njit(cache=True, fastmath=True)
def render_depth(
    tris: np.ndarray,
    ranges: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    near: float,
    far: float,
    inv_depth: np.ndarray,
    ids: np.ndarray,
    id_offset: int,
    write_ids: bool = True,
) -> None:
    """Rasterise ``tris[ranges]`` into ``inv_depth`` (1 / z in the optical frame, 0 = nothing).

    ``rot`` maps world vectors into the optical frame (z forward, x right, y down) and ``pos`` is
    the optical centre in the world. ``ids`` receives ``id_offset + triangle index`` per pixel.
    """
    vx = np.empty(4)
    vy = np.empty(4)
    vz = np.empty(4)
    cam = np.empty((3, 3))
    h, w = inv_depth.shape
    # frustum side planes: |x| <= kx z, |y| <= ky z (with a one-pixel margin)
    kx = (max(cx, w - 1 - cx) + 1.0) / fx
    ky = (max(cy, h - 1 - cy) + 1.0) / fy
    for r in range(ranges.shape[0]):
        for t in range(ranges[r, 0], ranges[r, 1]):
            nin = 0
            left = 0
            right = 0
            up = 0
            down = 0
            zmin = 1e300
            zmax = -1e300
            for k in range(3):
                dx = tris[t, k, 0] - pos[0]
                dy = tris[t, k, 1] - pos[1]
                dz = tris[t, k, 2] - pos[2]
                x = rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz
                y = rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz
                z = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
                cam[k, 0] = x
                cam[k, 1] = y
                cam[k, 2] = z
                if z >= near:
                    nin += 1
                zmin = min(zmin, z)
                zmax = max(zmax, z)
                if x < -kx * z:
                    left += 1
                elif x > kx * z:
                    right += 1
                if y < -ky * z:
                    up += 1
                elif y > ky * z:
                    down += 1
            if nin == 0 or zmin > far or left == 3 or right == 3 or up == 3 or down == 3:
                continue
            if nin == 3:
                _raster_triangle(
                    cam[0, 0], cam[0, 1], cam[0, 2], cam[1, 0], cam[1, 1], cam[1, 2],
                    cam[2, 0], cam[2, 1], cam[2, 2], fx, fy, cx, cy, inv_depth, ids, id_offset + t, write_ids,
                )
                continue
            # clip against z = near (Sutherland-Hodgman, one plane): up to 4 vertices
            n = 0
            for k in range(3):
                k2 = (k + 1) % 3
                z1 = cam[k, 2]
                z2 = cam[k2, 2]
                if z1 >= near:
                    vx[n] = cam[k, 0]
                    vy[n] = cam[k, 1]
                    vz[n] = z1
                    n += 1
                if (z1 >= near) != (z2 >= near):
                    f = (near - z1) / (z2 - z1)
                    vx[n] = cam[k, 0] + f * (cam[k2, 0] - cam[k, 0])
                    vy[n] = cam[k, 1] + f * (cam[k2, 1] - cam[k, 1])
                    vz[n] = near
                    n += 1
            for k in range(1, n - 1):
                _raster_triangle(
                    vx[0], vy[0], vz[0], vx[k], vy[k], vz[k], vx[k + 1], vy[k + 1], vz[k + 1],
                    fx, fy, cx, cy, inv_depth, ids, id_offset + t, write_ids,
                )


@numba.njit(cache=True, fastmath=True)
def cast_plane(
    tris: np.ndarray,
    ranges: np.ndarray,
    origin: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    normal: np.ndarray,
    cos_a: np.ndarray,
    sin_a: np.ndarray,
    angle_min: float,
    increment: float,
    wrap: bool,
    range_max: float,
    out: np.ndarray,
) -> None:
    """Cast the beams ``angle_min + k * increment`` in the plane (origin, e1, e2) into ``out``.

    ``out`` holds the nearest hit distance per beam (initialise it to inf).
    """
    nbeams = out.shape[0]
    turn = nbeams if wrap else max(nbeams, int(round(2.0 * math.pi / increment)))  # noqa: RUF046 - numba
    d = np.empty(3)
    pts = np.empty((2, 3))
    two_pi = 2.0 * math.pi
    for r in range(ranges.shape[0]):
        for t in range(ranges[r, 0], ranges[r, 1]):
            dmin = 1e300
            dmax = -1e300
            for k in range(3):
                d[k] = (
                    (tris[t, k, 0] - origin[0]) * normal[0]
                    + (tris[t, k, 1] - origin[1]) * normal[1]
                    + (tris[t, k, 2] - origin[2]) * normal[2]
                )
                dmin = min(dmin, d[k])
                dmax = max(dmax, d[k])
            if dmin > 0.0 or dmax < 0.0 or (dmin == 0.0 and dmax == 0.0):
                continue
            npts = 0
            for k in range(3):
                k2 = (k + 1) % 3
                da = d[k]
                db = d[k2]
                if (da <= 0.0 < db) or (db <= 0.0 < da):
                    f = da / (da - db)
                    if npts < 2:
                        for c in range(3):
                            pts[npts, c] = tris[t, k, c] + f * (tris[t, k2, c] - tris[t, k, c])
                    npts += 1
            if npts < 2:
                continue
            px = (pts[0, 0] - origin[0]) * e1[0] + (pts[0, 1] - origin[1]) * e1[1] + (pts[0, 2] - origin[2]) * e1[2]
            py = (pts[0, 0] - origin[0]) * e2[0] + (pts[0, 1] - origin[1]) * e2[1] + (pts[0, 2] - origin[2]) * e2[2]
            qx = (pts[1, 0] - origin[0]) * e1[0] + (pts[1, 1] - origin[1]) * e1[1] + (pts[1, 2] - origin[2]) * e1[2]
            qy = (pts[1, 0] - origin[0]) * e2[0] + (pts[1, 1] - origin[1]) * e2[1] + (pts[1, 2] - origin[2]) * e2[2]
            ex = qx - px
            ey = qy - py
            seg2 = ex * ex + ey * ey
            if seg2 < 1e-18:
                continue
            # nearest point of the segment to the origin: skip what is beyond range
            tt = -(px * ex + py * ey) / seg2
            tt = min(1.0, max(0.0, tt))
            nx = px + tt * ex
            ny = py + tt * ey
            if nx * nx + ny * ny > range_max * range_max:
                continue
            ta = math.atan2(py, px)
            tb = math.atan2(qy, qx)
            span = tb - ta
            while span > math.pi:
                span -= two_pi
            while span <= -math.pi:
                span += two_pi
            lo = ta if span >= 0 else tb
            span = abs(span)
            k0 = int(math.ceil((lo - angle_min) / increment - 1e-9))  # noqa: RUF046 - numba
            k1 = int(math.floor((lo + span - angle_min) / increment + 1e-9))  # noqa: RUF046 - numba
            for kk in range(k0, k1 + 1):
                idx = kk % turn  # angles are compared modulo one turn
                if idx < 0:
                    idx += turn
                if idx >= nbeams:
                    continue
                c = cos_a[idx]
                s = sin_a[idx]
                den = c * ey - s * ex
                if abs(den) < 1e-15:
                    continue
                rr = (px * ey - py * ex) / den
                ts = (px * s - py * c) / den
                if rr > 0.0 and -1e-9 <= ts <= 1.0 + 1e-9 and rr < out[idx]:
                    out[idx] = rr


@numba.njit(cache=True, fastmath=True)
def finish_depth(
    inv_depth: np.ndarray,
    normal: np.ndarray,
    uniform: np.ndarray,
    sigma_a: float,
    sigma_b: float,
    quantum: float,
    dropout: float,
    range_min: float,
    range_max: float,
) -> np.ndarray:
    """Inverse depth -> float32 metres with structured-light noise, quantisation, dropouts and
    the valid range (nan outside), in one pass. ``normal`` / ``uniform`` hold one sample per pixel."""
    h, w = inv_depth.shape
    out = np.empty((h, w), dtype=np.float32)
    inv_q = 1.0 / quantum if quantum > 0.0 else 0.0
    k = 0
    for j in range(h):
        for i in range(w):
            iz = inv_depth[j, i]
            value = np.nan
            if iz > 0.0 and uniform[k] >= dropout:
                z = 1.0 / iz
                z += normal[k] * (sigma_a + sigma_b * (z - 0.4) * (z - 0.4))
                if quantum > 0.0:
                    z = math.floor(z * inv_q + 0.5) * quantum
                if range_min <= z <= range_max:
                    value = z
            out[j, i] = value
            k += 1
    return out


def empty_depth(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """An inverse-depth buffer (0 = nothing) and a triangle-id buffer (-1) for :func:`render_depth`."""
    return np.zeros((height, width)), np.full((height, width), -1, dtype=np.int64)


def to_depth(inv_depth: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(inv_depth > 0, 1.0 / inv_depth, np.inf)
