"""2D scan registration: point-to-line ICP against a point submap, and a correlative search.

- :class:`PointSubmap`: points in the map frame (voxel-filtered) with their surface normals
  (PCA of the nearest neighbours) and a KD-tree.
- :func:`icp_point_to_line`: Gauss-Newton on point-to-line distances with a Huber kernel and an
  optional Gaussian prior on the pose (the odometry / IMU prediction), which keeps the estimate
  from sliding along a featureless corridor. Returns the pose, the Gauss-Newton information
  matrix and the inlier fraction.
- :class:`LikelihoodField` + :func:`correlative_search`: exhaustive search of a (yaw, x, y) window
  on a blurred occupancy field (Olson's correlative scan matching), in numba; used to find loop
  closures whose initial guess is far from the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree
from trenchbot.core.messages import LaserScan
from trenchbot.plugins.slam.geometry import wrap

Points = npt.NDArray[np.float64]


def scan_points(scan: LaserScan, *, min_range: float = 0.05, max_range: float = 30.0) -> Points:
    """Valid returns (N, 2) in the scan frame, limited to [min_range, max_range]."""
    r = scan.ranges.astype(np.float64)
    a = scan.angles
    ok = scan.valid_mask & (r >= min_range) & (r <= max_range)
    return np.column_stack((r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])))


def voxel_filter(points: Points, size: float) -> Points:
    """One point per ``size`` x ``size`` cell: the mean of the points in it."""
    if points.shape[0] == 0 or size <= 0:
        return points
    keys = np.floor(points / size).astype(np.int64)
    flat = keys[:, 0] * 73856093 ^ keys[:, 1] * 19349663
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    sums = np.zeros((counts.size, 2))
    np.add.at(sums, inverse, points)
    return sums / counts[:, None]


def estimate_normals(points: Points, tree: cKDTree, k: int = 7) -> tuple[Points, npt.NDArray[np.float64]]:
    """Unit normals (N, 2) by PCA of the k nearest neighbours, and a planarity score in [0, 1]."""
    n = points.shape[0]
    if n < 3:
        return np.tile([1.0, 0.0], (n, 1)), np.zeros(n)
    k = min(k, n)
    _, idx = tree.query(points, k=k)
    nb = points[idx]  # (N, k, 2)
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred) / k
    eigval, eigvec = np.linalg.eigh(cov)
    normals = eigvec[:, :, 0]  # smallest eigenvalue's vector
    planarity = 1.0 - eigval[:, 0] / np.maximum(eigval[:, 1], 1e-12)
    return normals, planarity


class PointSubmap:
    """Map-frame points with normals, ready for point-to-line ICP."""

    def __init__(self, points: Points, *, voxel: float = 0.05, normal_k: int = 7, min_planarity: float = 0.0):
        pts = voxel_filter(np.asarray(points, dtype=np.float64).reshape(-1, 2), voxel)
        self.points = pts
        self.tree = cKDTree(pts) if pts.shape[0] else None
        if pts.shape[0]:
            normals, planarity = estimate_normals(pts, self.tree, normal_k)  # type: ignore[arg-type]
        else:
            normals, planarity = np.zeros((0, 2)), np.zeros(0)
        self.normals = normals
        self.planarity = planarity
        self.min_planarity = min_planarity

    @classmethod
    def from_parts(cls, points: Points, normals: Points, *, voxel: float = 0.05) -> PointSubmap:
        """A submap from points whose normals are already known (one point kept per voxel, first wins)."""
        self = cls.__new__(cls)
        if points.shape[0] and voxel > 0:
            keys = np.floor(points / voxel).astype(np.int64)
            flat = keys[:, 0] * 73856093 ^ keys[:, 1] * 19349663
            _, first = np.unique(flat, return_index=True)
            points, normals = points[first], normals[first]
        self.points = points
        self.normals = normals
        self.planarity = np.ones(points.shape[0])
        self.min_planarity = 0.0
        self.tree = cKDTree(points) if points.shape[0] else None
        return self

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def grid(self, cell: float = 0.2) -> tuple:
        """Bucket index of the points for the numba matcher (built once per submap)."""
        cached = getattr(self, "_grid", None)
        if cached is None or cached[0] != cell:
            cached = (cell, *_build_grid(np.ascontiguousarray(self.points), cell))
            self._grid = cached
        return cached[1:]


@numba.njit(cache=True)
def _build_grid(points, cell):  # pragma: no cover - numba
    n = points.shape[0]
    ox = points[:, 0].min() - cell
    oy = points[:, 1].min() - cell
    nx = int((points[:, 0].max() - ox) / cell) + 2
    ny = int((points[:, 1].max() - oy) / cell) + 2
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = int((points[i, 0] - ox) / cell)
        cy = int((points[i, 1] - oy) / cell)
        keys[i] = cy * nx + cx
        counts[keys[i] + 1] += 1
    for c in range(nx * ny):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return ox, oy, nx, ny, counts, order


@numba.njit(cache=True, fastmath=True)
def _nearest(px, py, gate, pts, ox, oy, nx, ny, cell, start, order):  # pragma: no cover - numba
    """Index of the nearest grid point within ``gate`` of (px, py), or -1."""
    cx = int((px - ox) / cell)
    cy = int((py - oy) / cell)
    reach = int(gate / cell) + 1
    best = gate * gate
    best_i = -1
    for yy in range(max(cy - reach, 0), min(cy + reach + 1, ny)):
        for xx in range(max(cx - reach, 0), min(cx + reach + 1, nx)):
            c = yy * nx + xx
            for k in range(start[c], start[c + 1]):
                j = order[k]
                dx = pts[j, 0] - px
                dy = pts[j, 1] - py
                d = dx * dx + dy * dy
                if d < best:
                    best = d
                    best_i = j
    return best_i


@numba.njit(cache=True, fastmath=True)
def _icp_kernel(src, pts, nrm, ox, oy, nx, ny, cell, start, order, x0, max_iter, max_dist, min_dist,
                huber, sigma, prior, prior_info, use_prior, tol, inlier_dist):  # pragma: no cover - numba
    x = x0.copy()
    n = src.shape[0]
    gate = max_dist
    h = np.zeros((3, 3))
    converged = False
    it = 0
    inl = 0
    sq = 0.0
    for it in range(1, max_iter + 1):  # noqa: B007 - returned after the loop
        c = math.cos(x[2])
        s = math.sin(x[2])
        h[:, :] = 0.0
        g = np.zeros(3)
        found = 0
        inl = 0
        sq = 0.0
        for i in range(n):
            rx = c * src[i, 0] - s * src[i, 1]
            ry = s * src[i, 0] + c * src[i, 1]
            qx = rx + x[0]
            qy = ry + x[1]
            j = _nearest(qx, qy, gate, pts, ox, oy, nx, ny, cell, start, order)
            if j < 0:
                continue
            found += 1
            n0 = nrm[j, 0]
            n1 = nrm[j, 1]
            r = n0 * (qx - pts[j, 0]) + n1 * (qy - pts[j, 1])
            ar = abs(r)
            if ar < inlier_dist:
                inl += 1
                sq += r * r
            w = 1.0 if ar <= huber else huber / ar
            j2 = n0 * (-ry) + n1 * rx
            jac0, jac1 = n0, n1
            h[0, 0] += w * jac0 * jac0
            h[0, 1] += w * jac0 * jac1
            h[0, 2] += w * jac0 * j2
            h[1, 1] += w * jac1 * jac1
            h[1, 2] += w * jac1 * j2
            h[2, 2] += w * j2 * j2
            g[0] += w * jac0 * r
            g[1] += w * jac1 * r
            g[2] += w * j2 * r
        if found < 3:
            break
        h[1, 0] = h[0, 1]
        h[2, 0] = h[0, 2]
        h[2, 1] = h[1, 2]
        inv_s2 = 1.0 / (sigma * sigma)
        for a in range(3):
            g[a] *= inv_s2
            for b in range(3):
                h[a, b] *= inv_s2
        ht = h.copy()
        if use_prior:
            e = x - prior
            e[2] = (e[2] + math.pi) % (2.0 * math.pi) - math.pi
            ht += prior_info
            g += prior_info @ e
        for a in range(3):
            ht[a, a] += 1e-9
        step = -np.linalg.solve(ht, g)
        x += step
        x[2] = (x[2] + math.pi) % (2.0 * math.pi) - math.pi
        gate = max(min_dist, gate * 0.7)
        if abs(step[0]) + abs(step[1]) < tol and abs(step[2]) < tol and gate <= min_dist:
            converged = True
            break
    return x, h, inl, sq, it, converged


def scan_normals(points: Points, k: int = 7) -> Points:
    """Normals of a scan's own points (PCA of the k nearest neighbours)."""
    if points.shape[0] < 3:
        return np.tile([1.0, 0.0], (points.shape[0], 1))
    normals, _ = estimate_normals(points, cKDTree(points), k)
    return normals


@dataclass(slots=True)
class IcpResult:
    pose: npt.NDArray[np.float64]
    information: npt.NDArray[np.float64]  # 3x3 Gauss-Newton information, map frame, 1/m^2 and 1/rad^2
    inlier_fraction: float
    rmse: float
    iterations: int
    converged: bool


def icp_point_to_line(
    source: Points,
    submap: PointSubmap,
    initial: npt.ArrayLike,
    *,
    max_iterations: int = 25,
    max_distance: float = 0.5,
    min_distance: float = 0.12,
    huber: float = 0.03,
    sigma: float = 0.03,
    prior: npt.NDArray[np.float64] | None = None,
    prior_information: npt.NDArray[np.float64] | None = None,
    tolerance: float = 1e-5,
    inlier_distance: float = 0.1,
) -> IcpResult:
    """Register ``source`` (scan frame) to ``submap`` (map frame), starting from pose ``initial``.

    Gauss-Newton on point-to-line distances (Censi's PL-ICP residual) with a Huber kernel, in
    numba; correspondences are the nearest submap point within a gate that shrinks from
    ``max_distance`` to ``min_distance``. ``prior`` / ``prior_information`` add the term
    ``(x - prior)^T I (x - prior)`` (yaw wrapped). The information is that of the point terms only.
    """
    x = np.asarray(initial, dtype=np.float64).copy()
    if len(submap) < 3 or source.shape[0] < 3:
        return IcpResult(x, np.zeros((3, 3)), 0.0, math.inf, 0, False)
    ox, oy, nx, ny, start, order = submap.grid(max(0.2, min_distance))
    use_prior = prior is not None and prior_information is not None
    pr = np.asarray(prior if use_prior else x, dtype=np.float64)
    pi = np.asarray(prior_information if use_prior else np.zeros((3, 3)), dtype=np.float64)
    pose, h, inl, sq, it, converged = _icp_kernel(
        np.ascontiguousarray(source, dtype=np.float64), submap.points, np.ascontiguousarray(submap.normals),
        ox, oy, nx, ny, max(0.2, min_distance), start, order, x, max_iterations, max_distance, min_distance,
        huber, sigma, pr, pi, use_prior, tolerance, inlier_distance,
    )
    rmse = math.sqrt(sq / inl) if inl else math.inf
    return IcpResult(pose, h, inl / source.shape[0], rmse, int(it), bool(converged))


# --------------------------------------------------------------------------- correlative search


class LikelihoodField:
    """A grid of exp(-d^2 / 2 s^2), d = distance to the nearest map point (Thrun's likelihood field)."""

    def __init__(self, points: Points, *, resolution: float = 0.05, sigma: float = 0.1, margin: float = 1.0):
        self.resolution = resolution
        lo = points.min(axis=0) - margin
        hi = points.max(axis=0) + margin
        shape = np.ceil((hi - lo) / resolution).astype(int) + 1
        occupied = np.ones((shape[1], shape[0]), dtype=bool)  # rows = y
        cells = np.floor((points - lo) / resolution).astype(int)
        occupied[cells[:, 1], cells[:, 0]] = False
        dist = distance_transform_edt(occupied) * resolution
        self.field = np.exp(-(dist**2) / (2 * sigma**2)).astype(np.float32)
        self.origin = lo


@numba.njit(cache=True, fastmath=True)
def _correlate(field, origin_x, origin_y, res, px, py, x0, y0, yaws, n_xy, step):  # pragma: no cover - numba
    best = -1.0
    best_i = 0
    best_j = 0
    best_k = 0
    rows, cols = field.shape
    n = px.shape[0]
    for k in range(yaws.shape[0]):
        c = math.cos(yaws[k])
        s = math.sin(yaws[k])
        rx = np.empty(n)
        ry = np.empty(n)
        for p in range(n):
            rx[p] = c * px[p] - s * py[p]
            ry[p] = s * px[p] + c * py[p]
        for i in range(-n_xy, n_xy + 1):
            tx = x0 + i * step
            for j in range(-n_xy, n_xy + 1):
                ty = y0 + j * step
                total = 0.0
                for p in range(n):
                    col = int((rx[p] + tx - origin_x) / res)
                    row = int((ry[p] + ty - origin_y) / res)
                    if 0 <= row < rows and 0 <= col < cols:
                        total += field[row, col]
                if total > best:
                    best = total
                    best_i = i
                    best_j = j
                    best_k = k
    return best / max(n, 1), x0 + best_i * step, y0 + best_j * step, yaws[best_k]


def correlative_search(
    field: LikelihoodField,
    source: Points,
    guess: npt.ArrayLike,
    *,
    window_xy: float = 1.0,
    window_yaw: float = math.radians(15.0),
    step_xy: float = 0.1,
    step_yaw: float = math.radians(2.0),
    max_points: int = 200,
) -> tuple[float, npt.NDArray[np.float64]]:
    """Best (score in [0, 1], pose) of ``source`` on ``field`` in a window around ``guess``.

    The search is coarse (``step_xy``, ``step_yaw``); refine the result with ICP. At most
    ``max_points`` source points (evenly subsampled) are scored.
    """
    g = np.asarray(guess, dtype=np.float64)
    if source.shape[0] > max_points:
        source = source[:: math.ceil(source.shape[0] / max_points)]
    n_yaw = round(window_yaw / step_yaw)
    yaws = g[2] + np.arange(-n_yaw, n_yaw + 1) * step_yaw
    n_xy = round(window_xy / step_xy)
    score, x, y, yaw = _correlate(
        field.field, field.origin[0], field.origin[1], field.resolution,
        np.ascontiguousarray(source[:, 0]), np.ascontiguousarray(source[:, 1]),
        g[0], g[1], yaws, n_xy, step_xy,
    )
    return float(score), np.array([x, y, float(wrap(yaw))])
