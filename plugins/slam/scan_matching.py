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
from trenchbot.plugins.slam.geometry import transform_points, wrap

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

    def __len__(self) -> int:
        return int(self.points.shape[0])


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

    The correspondence gate shrinks from ``max_distance`` to ``min_distance`` over the iterations.
    ``prior`` / ``prior_information`` add the term ``(x - prior)^T I (x - prior)`` (yaw wrapped).
    """
    x = np.asarray(initial, dtype=np.float64).copy()
    if submap.tree is None or source.shape[0] < 3:
        return IcpResult(x, np.zeros((3, 3)), 0.0, math.inf, 0, False)
    n = source.shape[0]
    gate = max_distance
    converged = False
    it = 0
    inliers = np.zeros(n, dtype=bool)
    residual = np.zeros(n)
    h = np.zeros((3, 3))
    for it in range(1, max_iterations + 1):
        moved = transform_points(x, source)
        dist, idx = submap.tree.query(moved, k=1, distance_upper_bound=gate)
        found = np.isfinite(dist)
        if found.sum() < 3:
            break
        q = moved[found]
        m = submap.points[idx[found]]
        nrm = submap.normals[idx[found]]
        residual_f = np.einsum("ij,ij->i", nrm, q - m)
        # d(q)/d(yaw) = perp(q - t)
        rel = q - x[:2]
        dq_dyaw = np.column_stack((-rel[:, 1], rel[:, 0]))
        jac = np.column_stack((nrm[:, 0], nrm[:, 1], np.einsum("ij,ij->i", nrm, dq_dyaw)))
        abs_r = np.abs(residual_f)
        w = np.where(abs_r <= huber, 1.0, huber / np.maximum(abs_r, 1e-12))
        jw = jac * w[:, None]
        h = (jw.T @ jac) / sigma**2
        g = (jw.T @ residual_f) / sigma**2
        if prior is not None and prior_information is not None:
            e = x - prior
            e[2] = wrap(e[2])
            h_total = h + prior_information
            g = g + prior_information @ e
        else:
            h_total = h
        try:
            step = -np.linalg.solve(h_total + 1e-9 * np.eye(3), g)
        except np.linalg.LinAlgError:
            break
        x = x + step
        x[2] = wrap(x[2])
        inliers = np.zeros(n, dtype=bool)
        inliers[np.flatnonzero(found)] = abs_r < inlier_distance
        residual = np.zeros(n)
        residual[np.flatnonzero(found)] = residual_f
        gate = max(min_distance, gate * 0.7)
        if abs(step[0]) + abs(step[1]) < tolerance and abs(step[2]) < tolerance and gate <= min_distance:
            converged = True
            break
    inl = int(inliers.sum())
    rmse = float(np.sqrt(np.mean(residual[inliers] ** 2))) if inl else math.inf
    return IcpResult(x, h, inl / n, rmse, it, converged)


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
    step_xy: float = 0.05,
    step_yaw: float = math.radians(1.0),
) -> tuple[float, npt.NDArray[np.float64]]:
    """Best (score in [0, 1], pose) of ``source`` on ``field`` in a window around ``guess``."""
    g = np.asarray(guess, dtype=np.float64)
    n_yaw = int(round(window_yaw / step_yaw))
    yaws = g[2] + np.arange(-n_yaw, n_yaw + 1) * step_yaw
    n_xy = int(round(window_xy / step_xy))
    score, x, y, yaw = _correlate(
        field.field, field.origin[0], field.origin[1], field.resolution,
        np.ascontiguousarray(source[:, 0]), np.ascontiguousarray(source[:, 1]),
        g[0], g[1], yaws, n_xy, step_xy,
    )
    return float(score), np.array([x, y, float(wrap(yaw))])
