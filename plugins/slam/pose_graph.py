"""A 2D pose graph and its optimisers: sparse Gauss-Newton / Levenberg-Marquardt (scipy) and gtsam.

Nodes are keyframe poses ``(x, y, yaw)``; factors are relative-pose measurements with a 3x3
information matrix and an optional robust kernel (Huber or Cauchy, applied by iteratively
re-weighted least squares). Node 0 is held by a strong prior. The scipy optimiser is the
default; ``backend="gtsam"`` uses gtsam's Levenberg-Marquardt when gtsam is installed (same
factors, same kernels), and ``"auto"`` picks gtsam when importable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from trenchbot.core.errors import SlamError
from trenchbot.plugins.slam.geometry import between, wrap

Kernel = Literal["none", "huber", "cauchy"]


@dataclass(slots=True)
class Factor:
    """``between(x_i, x_j) ~ measurement`` with ``information`` (3x3, frame of node i)."""

    i: int
    j: int
    measurement: npt.NDArray[np.float64]
    information: npt.NDArray[np.float64]
    kind: str = "registration"
    kernel: Kernel = "none"
    kernel_scale: float = 1.0


@dataclass
class OptimizationReport:
    iterations: int = 0
    initial_cost: float = 0.0
    final_cost: float = 0.0
    backend: str = "scipy"
    downweighted: int = 0  # robust factors whose final weight is below 0.1 (likely outliers)
    details: dict[str, float] = field(default_factory=dict)


class PoseGraph:
    def __init__(self) -> None:
        self.poses = np.zeros((0, 3))
        self.factors: list[Factor] = []

    def add_node(self, pose: npt.ArrayLike) -> int:
        self.poses = np.vstack([self.poses, np.asarray(pose, dtype=np.float64).reshape(1, 3)])
        return self.poses.shape[0] - 1

    def add_factor(self, factor: Factor) -> None:
        n = self.poses.shape[0]
        if not (0 <= factor.i < n and 0 <= factor.j < n) or factor.i == factor.j:
            raise SlamError(f"pose graph factor {factor.kind} between nodes {factor.i} and {factor.j} (have {n})")
        self.factors.append(factor)

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    # ------------------------------------------------------------------ optimisation

    def optimize(
        self, *, iterations: int = 15, backend: str = "scipy", fixed: int = 0, tolerance: float = 1e-6
    ) -> OptimizationReport:
        if len(self) < 2 or not self.factors:
            return OptimizationReport()
        if backend in ("auto", "gtsam"):
            try:
                import gtsam  # noqa: F401
            except ImportError:
                if backend == "gtsam":
                    raise SlamError("pose graph backend 'gtsam' requested but gtsam is not installed "
                                    "(pip install gtsam)") from None
                backend = "scipy"
            else:
                return self._optimize_gtsam(iterations, fixed)
        return self._optimize_scipy(iterations, fixed, tolerance)

    def _arrays(self) -> tuple[np.ndarray, ...]:
        f = self.factors
        ii = np.array([x.i for x in f])
        jj = np.array([x.j for x in f])
        z = np.array([x.measurement for x in f])
        info = np.array([x.information for x in f])
        # whitening: info = L L^T, whitened residual = L^T e
        eye = 1e-12 * np.eye(3)
        chol = np.linalg.cholesky(info + eye)
        kernel = np.array([{"none": 0, "huber": 1, "cauchy": 2}[x.kernel] for x in f])
        scale = np.array([x.kernel_scale for x in f])
        return ii, jj, z, chol, kernel, scale

    @staticmethod
    def _residuals(poses: np.ndarray, ii: np.ndarray, jj: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, ...]:
        xi, xj = poses[ii], poses[jj]
        ci, si = np.cos(xi[:, 2]), np.sin(xi[:, 2])
        dx, dy = xj[:, 0] - xi[:, 0], xj[:, 1] - xi[:, 1]
        d = np.column_stack((ci * dx + si * dy, -si * dx + ci * dy))  # R_i^T (t_j - t_i)
        cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
        u = d - z[:, :2]
        e = np.column_stack((cz * u[:, 0] + sz * u[:, 1], -sz * u[:, 0] + cz * u[:, 1],
                             wrap(xj[:, 2] - xi[:, 2] - z[:, 2])))
        m = len(ii)
        # Jacobians of e (3) w.r.t. x_i (3) and x_j (3)
        rzt = np.zeros((m, 2, 2))
        rzt[:, 0, 0], rzt[:, 0, 1], rzt[:, 1, 0], rzt[:, 1, 1] = cz, sz, -sz, cz
        rit = np.zeros((m, 2, 2))
        rit[:, 0, 0], rit[:, 0, 1], rit[:, 1, 0], rit[:, 1, 1] = ci, si, -si, ci
        jd = np.column_stack((d[:, 1], -d[:, 0]))  # -J d with J = [[0,-1],[1,0]]
        ai = np.zeros((m, 3, 3))
        aj = np.zeros((m, 3, 3))
        ai[:, :2, :2] = -np.einsum("mab,mbc->mac", rzt, rit)
        ai[:, :2, 2] = np.einsum("mab,mb->ma", rzt, jd)
        ai[:, 2, 2] = -1.0
        aj[:, :2, :2] = np.einsum("mab,mbc->mac", rzt, rit)
        aj[:, 2, 2] = 1.0
        return e, ai, aj

    def _optimize_scipy(self, iterations: int, fixed: int, tolerance: float) -> OptimizationReport:
        ii, jj, z, chol, kernel, scale = self._arrays()
        n = len(self)
        poses = self.poses.copy()
        report = OptimizationReport(backend="scipy")
        lam = 1e-4
        lt = np.transpose(chol, (0, 2, 1))

        def evaluate(p: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            e, ai, aj = self._residuals(p, ii, jj, z)
            we = np.einsum("mab,mb->ma", lt, e)
            s2 = np.einsum("ma,ma->m", we, we)
            w = robust_weights(s2, kernel, scale)
            cost = float(np.sum(robust_cost(s2, kernel, scale)))
            return cost, we, w, ai, aj

        cost, we, w, ai, aj = evaluate(poses)
        report.initial_cost = cost
        rows = np.concatenate([3 * np.repeat(np.arange(len(ii)), 9) + np.tile(np.repeat(np.arange(3), 3), len(ii))] * 2)
        cols_i = (3 * ii[:, None] + np.tile(np.arange(3), 3)[None, :]).reshape(-1)
        cols_j = (3 * jj[:, None] + np.tile(np.arange(3), 3)[None, :]).reshape(-1)
        cols = np.concatenate([cols_i, cols_j])
        for it in range(1, iterations + 1):
            sw = np.sqrt(w)[:, None, None]
            wi = sw * np.einsum("mab,mbc->mac", lt, ai)
            wj = sw * np.einsum("mab,mbc->mac", lt, aj)
            jac = sp.csr_matrix((np.concatenate([wi.reshape(-1), wj.reshape(-1)]), (rows, cols)),
                                shape=(3 * len(ii), 3 * n))
            r = (np.sqrt(w)[:, None] * we).reshape(-1)
            h = (jac.T @ jac).tocsc()
            g = jac.T @ r
            # hold node `fixed` with a stiff prior
            prior = np.zeros(3 * n)
            prior[3 * fixed : 3 * fixed + 3] = 1e12
            diag = h.diagonal()
            improved = False
            for _ in range(6):
                a = h + sp.diags(prior + lam * (diag + 1e-9))
                step = -spsolve(a.tocsc(), g)
                if not np.all(np.isfinite(step)):
                    lam *= 10
                    continue
                cand = poses + step.reshape(n, 3)
                cand[:, 2] = wrap(cand[:, 2])
                new_cost, new_we, new_w, new_ai, new_aj = evaluate(cand)
                if new_cost <= cost:
                    improved = True
                    rel = (cost - new_cost) / max(cost, 1e-12)
                    poses, cost, we, w, ai, aj = cand, new_cost, new_we, new_w, new_ai, new_aj
                    lam = max(lam / 10, 1e-9)
                    break
                lam *= 10
            report.iterations = it
            if not improved or rel < tolerance:
                break
        self.poses = poses
        report.final_cost = cost
        report.downweighted = int(np.sum((kernel > 0) & (w < 0.1)))
        return report

    def _optimize_gtsam(self, iterations: int, fixed: int) -> OptimizationReport:
        import gtsam

        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for k, p in enumerate(self.poses):
            values.insert(k, gtsam.Pose2(float(p[0]), float(p[1]), float(p[2])))
        graph.add(gtsam.PriorFactorPose2(fixed, gtsam.Pose2(*self.poses[fixed]),
                                         gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
        for f in self.factors:
            # gtsam Pose2 tangent order is (x, y, theta), as ours
            noise = gtsam.noiseModel.Gaussian.Information(f.information + 1e-12 * np.eye(3))
            if f.kernel == "huber":
                noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(f.kernel_scale), noise)
            elif f.kernel == "cauchy":
                noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(f.kernel_scale), noise)
            graph.add(gtsam.BetweenFactorPose2(f.i, f.j, gtsam.Pose2(*f.measurement), noise))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(iterations)
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        initial = graph.error(values)
        result = optimizer.optimize()
        self.poses = np.array([[result.atPose2(k).x(), result.atPose2(k).y(), result.atPose2(k).theta()]
                               for k in range(len(self))])
        return OptimizationReport(optimizer.iterations(), float(initial), float(graph.error(result)), "gtsam")

    def residual_norms(self) -> npt.NDArray[np.float64]:
        """Whitened residual norm of every factor at the current poses."""
        ii, jj, z, chol, _, _ = self._arrays()
        e, _, _ = self._residuals(self.poses, ii, jj, z)
        we = np.einsum("mba,mb->ma", chol, e)
        return np.sqrt(np.einsum("ma,ma->m", we, we))


def robust_weights(s2: np.ndarray, kernel: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """IRLS weights for squared whitened residuals ``s2``."""
    s = np.sqrt(s2)
    w = np.ones_like(s2)
    hub = kernel == 1
    w[hub] = np.where(s[hub] <= scale[hub], 1.0, scale[hub] / np.maximum(s[hub], 1e-12))
    cau = kernel == 2
    w[cau] = 1.0 / (1.0 + s2[cau] / scale[cau] ** 2)
    return w


def robust_cost(s2: np.ndarray, kernel: np.ndarray, scale: np.ndarray) -> np.ndarray:
    s = np.sqrt(s2)
    c = 0.5 * s2.copy()
    hub = kernel == 1
    c[hub] = np.where(s[hub] <= scale[hub], 0.5 * s2[hub], scale[hub] * (s[hub] - 0.5 * scale[hub]))
    cau = kernel == 2
    c[cau] = 0.5 * scale[cau] ** 2 * np.log1p(s2[cau] / scale[cau] ** 2)
    return c


def relative(poses: np.ndarray, i: int, j: int) -> np.ndarray:
    return between(poses[i], poses[j])


def information_from_sigmas(sx: float, sy: float, syaw: float) -> np.ndarray:
    return np.diag([1.0 / sx**2, 1.0 / sy**2, 1.0 / syaw**2])


__all__ = ["Factor", "OptimizationReport", "PoseGraph", "information_from_sigmas", "math", "relative"]
