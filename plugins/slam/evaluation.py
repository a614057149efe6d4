"""Trajectory metrics: Kümmerle relations, ATE (Umeyama SE(2)), RPE per metre, map length; TUM files.

- Relations (Kümmerle et al. 2009; the Cartographer paper's Table II): each line
  ``t1 t2 x y z roll pitch yaw`` is the true motion from the pose at laser stamp t1 to the pose at
  t2, in t1's frame. The error of the estimated motion is reported as mean +- std of its absolute
  translation (m) and rotation (deg), and of their squares.
- ATE: the estimate aligned to the ground truth by the least-squares rigid motion (Umeyama,
  no scale), RMSE of the position differences. RPE: error of the relative motion over every pair of
  poses ``delta`` metres of ground-truth travel apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from trenchbot.core.errors import LogFormatError
from trenchbot.core.fileio import atomic_write_text
from trenchbot.plugins.slam.geometry import between, wrap


@dataclass(slots=True)
class Relations:
    t1: np.ndarray
    t2: np.ndarray
    motion: np.ndarray  # (N, 3) x, y, yaw


def read_relations(path: str | Path) -> Relations:
    """Parse a relations file; a :class:`LogFormatError` names the line that does not parse."""
    path = Path(path)
    rows = []
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read relations: {exc.strerror or exc}") from None
    for number, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if len(tokens) < 8:
            raise LogFormatError(f"{path}: line {number}: relation needs 8 fields (t1 t2 x y z roll pitch yaw), "
                                 f"got {len(tokens)}")
        try:
            values = [float(v) for v in tokens[:8]]
        except ValueError:
            raise LogFormatError(f"{path}: line {number}: relation fields must be numbers") from None
        rows.append(values)
    if not rows:
        raise LogFormatError(f"{path}: no relations")
    a = np.array(rows)
    return Relations(a[:, 0], a[:, 1], a[:, [2, 3, 7]])


def score_relations(
    stamps: np.ndarray, poses: np.ndarray, relations: Relations, *, tolerance: float = 1e-3
) -> dict[str, float]:
    """Kümmerle's metric of a trajectory (one pose per stamp) against ``relations``."""
    order = np.argsort(stamps)
    s = stamps[order]
    p = poses[order]

    def lookup(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(s, t), 1, len(s) - 1)
        left = np.abs(s[k - 1] - t) <= np.abs(s[k] - t)
        k = np.where(left, k - 1, k)
        return k, np.abs(s[k] - t) <= tolerance

    i, ok1 = lookup(relations.t1)
    j, ok2 = lookup(relations.t2)
    ok = ok1 & ok2
    est = between(p[i[ok]], p[j[ok]])
    gt = relations.motion[ok]
    trans = np.hypot(est[:, 0] - gt[:, 0], est[:, 1] - gt[:, 1])
    rotd = np.degrees(np.abs(wrap(est[:, 2] - gt[:, 2])))
    return {
        "relations": int(ok.size),
        "matched": int(ok.sum()),
        "trans_mean_m": float(trans.mean()),
        "trans_std_m": float(trans.std()),
        "trans_sq_mean": float((trans**2).mean()),
        "trans_sq_std": float((trans**2).std()),
        "rot_mean_deg": float(rotd.mean()),
        "rot_std_deg": float(rotd.std()),
        "rot_sq_mean": float((rotd**2).mean()),
        "rot_sq_std": float((rotd**2).std()),
        "trans_max_m": float(trans.max()),
        "rot_max_deg": float(rotd.max()),
    }


def align_se2(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (2x2) and translation t minimising sum |R est + t - gt|^2 (Umeyama, no scale)."""
    mu_e, mu_g = est.mean(axis=0), gt.mean(axis=0)
    cov = (gt - mu_g).T @ (est - mu_e)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1.0, d]) @ vt
    return r, mu_g - r @ mu_e


def ate(est_xy: np.ndarray, gt_xy: np.ndarray) -> float:
    """Absolute trajectory error (RMSE, m) after rigid alignment."""
    if len(est_xy) < 2:
        return float("nan")
    r, t = align_se2(est_xy, gt_xy)
    diff = (est_xy @ r.T + t) - gt_xy
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def rpe_per_metre(est: np.ndarray, gt: np.ndarray, delta: float = 1.0) -> dict[str, float]:
    """Relative pose error over ``delta`` m of true travel: mean translation (m) and rotation (deg)."""
    if len(gt) < 2:
        return {"rpe_trans_m": float("nan"), "rpe_rot_deg": float("nan"), "rpe_pairs": 0}
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(gt[:, :2], axis=0).T))])
    j = np.searchsorted(dist, dist + delta)
    ok = j < len(gt)
    i = np.flatnonzero(ok)
    j = j[ok]
    if i.size == 0:
        return {"rpe_trans_m": float("nan"), "rpe_rot_deg": float("nan"), "rpe_pairs": 0}
    de = between(est[i], est[j])
    dg = between(gt[i], gt[j])
    err = between(dg, de)
    return {
        "rpe_trans_m": float(np.mean(np.hypot(err[:, 0], err[:, 1]))),
        "rpe_rot_deg": float(np.degrees(np.mean(np.abs(err[:, 2])))),
        "rpe_pairs": int(i.size),
    }


def path_length(xy: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def write_tum(path: str | Path, stamps: np.ndarray, poses: np.ndarray, z: float = 0.0) -> Path:
    """TUM trajectory: ``stamp x y z qx qy qz qw`` per line (planar: rotation about z)."""
    path = Path(path)
    half = poses[:, 2] / 2.0
    lines = [
        f"{t:.6f} {p[0]:.6f} {p[1]:.6f} {z:.6f} 0 0 {math.sin(h):.9f} {math.cos(h):.9f}"
        for t, p, h in zip(stamps, poses, half, strict=True)
    ]
    atomic_write_text(path, "\n".join(lines) + ("\n" if lines else ""))
    return path


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and (x, y, yaw) of a TUM file."""
    path = Path(path)
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if len(tokens) != 8:
            raise LogFormatError(f"{path}: line {number}: TUM lines have 8 fields, got {len(tokens)}")
        rows.append([float(v) for v in tokens])
    a = np.array(rows).reshape(-1, 8)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return a[:, 0], np.column_stack((a[:, 1], a[:, 2], yaw))
