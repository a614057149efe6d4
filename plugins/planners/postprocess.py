"""Path post-processing: the paper's smoothing (section 3.4 III) and improved A*'s node deletion.

Both take and return waypoint cells (K x 2, row/col). Smoothing is offered to every planner so that
inflection points are compared on equal terms (Table 1).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from trenchbot.plugins.planners.geometry import segment_status


@nb.njit(cache=True)
def _smooth(blocked, pts, allow_corner):  # type: ignore[no-untyped-def]
    n = pts.shape[0]
    out = np.empty_like(pts)
    if n <= 2:
        out[:n] = pts
        return out[:n]
    out[0] = pts[0]
    out[1] = pts[1]
    m = 2
    for k in range(2, n):
        gr, gc = out[m - 2, 0], out[m - 2, 1]
        pr, pc = out[m - 1, 0], out[m - 1, 1]
        r, c = pts[k, 0], pts[k, 1]
        # same direction as the parent's move: the parent is redundant
        d1r, d1c = pr - gr, pc - gc
        d2r, d2c = r - pr, c - pc
        if d1r * d2c - d1c * d2r == 0 and d1r * d2r + d1c * d2c > 0:
            out[m - 1, 0] = r
            out[m - 1, 1] = c
            continue
        status = segment_status(blocked, gr, gc, r, c)
        if status == 0 or (allow_corner and status == 1):
            out[m - 1, 0] = r  # the grandparent becomes the node's parent
            out[m - 1, 1] = c
        else:
            out[m, 0] = r
            out[m, 1] = c
            m += 1
    return out[:m].copy()


def smooth_path(waypoints: np.ndarray, blocked: np.ndarray, *, allow_corner: bool = False) -> np.ndarray:
    """The paper's smoothing: from the second node on, drop a parent that its child continues
    straight, otherwise link the grandparent to the node when that segment is collision-free.

    Collision-free means legal (no occupied cell entered, no occupied corner touched) unless
    ``allow_corner``. Repeated until nothing changes, so the result does not depend on how far one
    pass reached.
    """
    pts = np.ascontiguousarray(waypoints, dtype=np.int64)
    grid = np.ascontiguousarray(blocked, dtype=np.bool_)
    while True:
        out = _smooth(grid, pts, allow_corner)
        if len(out) == len(pts):
            return out
        pts = out


def delete_redundant_nodes(cells: np.ndarray) -> np.ndarray:
    """Improved A* (the paper's ref. 25): of three consecutive nodes whose ends are 8-neighbours,
    delete the middle one, even where the new diagonal passes an obstacle's vertex; then drop the
    collinear nodes so that only turning points remain."""
    pts = [(int(p[0]), int(p[1])) for p in np.asarray(cells, dtype=np.int64)]
    out: list[tuple[int, int]] = []
    for p in pts:
        out.append(p)
        while len(out) >= 3:
            a, c = out[-3], out[-1]
            if max(abs(a[0] - c[0]), abs(a[1] - c[1])) == 1:
                del out[-2]
            else:
                break
    from trenchbot.plugins.planners.geometry import compress_collinear

    return compress_collinear(np.array(out, dtype=np.int64).reshape(-1, 2))
