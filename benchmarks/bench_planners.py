"""Grid A* speed against its peers on MovingAI queries, all in one process on the same queries.

    python benchmarks/bench_planners.py [--queries 50] [--slow 8] [--seed 0] [--maps maze512-1-0 ...]

Per map, a seeded sample of ``--queries`` scenario queries is run by:

- ours: ``search.grid_search`` (numba; octile, no corner cutting; the search plus the path trace),
  and the whole ``astar`` plugin call ``plan_cells`` (input checks, search, statistics) beside it;
- pyastar2d (C++; diagonal cost 1 and corner cutting, so not octile-optimal; includes its own
  per-call weights copy, as its API does);
- pathfinding (``AStarFinder``, ``DiagonalMovement.only_when_no_obstacle``: the MovingAI rule;
  ``grid.cleanup()`` between queries is not timed);
- scipy ``csgraph.dijkstra`` single source (graph built once per map, not timed);
- on the first ``--slow`` queries only: PythonRobotics-style A* (benchmarks/peers) and our A* in plain
  Python with heapq (the "before numba" point).

Prints the median ms per query of each, and the ratios on the same queries. Our path lengths are
checked against the scenario optimum while timing.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from peers.heapq_astar import heapq_astar  # noqa: E402
from peers.pythonrobotics_astar import PythonRoboticsAStar  # noqa: E402
from trenchbot.core.context import RuntimeContext  # noqa: E402
from trenchbot.plugins.planners.astar import AStarPlanner  # noqa: E402
from trenchbot.plugins.planners.geometry import clearance_field  # noqa: E402
from trenchbot.plugins.planners.movingai import read_map, read_scen  # noqa: E402
from trenchbot.plugins.planners.search import grid_search  # noqa: E402

DEFAULT_MAPS = ["maze512-1-0", "random512-10-0", "8room_000", "den312d", "maze-32-32-2", "room-32-32-4"]
SCEN = {"maze-32-32-2": "maze-32-32-2-random-1.scen", "room-32-32-4": "room-32-32-4-random-1.scen"}


def timed(fn, *args, **kwargs):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, (time.perf_counter() - t0) * 1000.0


def scipy_graph(blocked: np.ndarray):  # type: ignore[no-untyped-def]
    """8-neighbour graph with the no-corner-cutting rule, as a CSR matrix."""
    from scipy.sparse import coo_matrix

    rows, cols = blocked.shape
    free = ~blocked
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            a &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
        s = idx[r0:r1, c0:c1][a]
        d = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][a]
        src += [s, d]
        dst += [d, s]
        w += [np.full(len(s) * 2, math.sqrt(2.0) if dr and dc else 1.0)]
    return coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
                      shape=(rows * cols, rows * cols)).tocsr()


def bench_map(name: str, data: Path, n_queries: int, n_slow: int, seed: int) -> dict[str, float]:
    import pyastar2d
    from pathfinding.core.diagonal_movement import DiagonalMovement
    from pathfinding.core.grid import Grid
    from pathfinding.finder.a_star import AStarFinder
    from scipy.sparse.csgraph import dijkstra

    grid = read_map(data / "maps" / f"{name}.map")
    scen = data / "scen" / SCEN.get(name, f"{name}.map.scen" if (data / "scen" / f"{name}.map.scen").exists()
                                     else f"{name}-random-1.scen")
    queries = read_scen(scen)
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(queries), size=min(n_queries, len(queries)), replace=False)
    sample = [queries[i] for i in picks]
    blocked = grid.blocked
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    pf_grid = Grid(matrix=(~blocked).astype(int).tolist())
    pf_finder = AStarFinder(diagonal_movement=DiagonalMovement.only_when_no_obstacle)
    graph = scipy_graph(blocked)
    planner = AStarPlanner({}, context=RuntimeContext())
    planner.setup()
    clearance = clearance_field(blocked)
    grid_search(blocked, sample[0].start_cell, sample[0].goal_cell)  # compile / load the numba cache
    planner.plan_cells(blocked, sample[0].start_cell, sample[0].goal_cell, clearance=clearance)
    t: dict[str, list[float]] = {k: [] for k in ("ours", "ours_plugin", "pyastar2d", "pathfinding", "scipy", "pr", "heapq")}
    worst = 0.0
    for k, q in enumerate(sample):
        out, ms = timed(grid_search, blocked, q.start_cell, q.goal_cell)
        t["ours"].append(ms)
        worst = max(worst, abs(out.cost - q.optimal) / max(q.optimal, 1e-9))
        _, ms = timed(planner.plan_cells, blocked, q.start_cell, q.goal_cell, clearance=clearance)
        t["ours_plugin"].append(ms)
        _, ms = timed(pyastar2d.astar_path, weights, q.start_cell, q.goal_cell, allow_diagonal=True)
        t["pyastar2d"].append(ms)
        start, end = pf_grid.node(*q.start), pf_grid.node(*q.goal)
        _, ms = timed(pf_finder.find_path, start, end, pf_grid)
        pf_grid.cleanup()
        t["pathfinding"].append(ms)
        _, ms = timed(dijkstra, graph, indices=q.start_cell[0] * grid.width + q.start_cell[1])
        t["scipy"].append(ms)
        if k < n_slow:
            pr = PythonRoboticsAStar(blocked)
            _, ms = timed(pr.planning, q.start[0], q.start[1], q.goal[0], q.goal[1])
            t["pr"].append(ms)
            _, ms = timed(heapq_astar, blocked, q.start_cell, q.goal_cell)
            t["heapq"].append(ms)
    med = {k: float(np.median(v)) for k, v in t.items() if v}
    ours_slow = float(np.median(t["ours"][: len(t["pr"])]))
    row = {
        "map": name, "queries": len(sample), "slow_queries": len(t["pr"]), "worst_rel_error": worst, **med,
        "ratio_pyastar2d": med["ours"] / med["pyastar2d"],
        "ratio_plugin_pyastar2d": med["ours_plugin"] / med["pyastar2d"],
        "speedup_pr": float(np.median(t["pr"])) / ours_slow,
        "speedup_heapq": float(np.median(t["heapq"])) / ours_slow,
        "speedup_pathfinding": med["pathfinding"] / med["ours"],
    }
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent.parent / "shared" / "data" / "movingai")
    ap.add_argument("--maps", nargs="*", default=DEFAULT_MAPS)
    ap.add_argument("--queries", type=int, default=50)
    ap.add_argument("--slow", type=int, default=8, help="queries for the pure-Python peers")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_implementation()} "
          f"{platform.python_version()}; median ms per query; seed {args.seed}")
    head = (f"{'map':16s} {'n':>4s} {'ours':>8s} {'plugin':>8s} {'pyastar2d':>9s} {'pathfind':>9s} {'scipy':>8s} "
            f"{'PR (n)':>12s} {'heapq':>9s} | {'ours/pya':>8s} {'plug/pya':>8s} {'PR/ours':>8s} {'heapq/ours':>10s} "
            f"{'pf/ours':>8s} {'max err':>8s}")
    print(head)
    print("-" * len(head))
    for name in args.maps:
        r = bench_map(name, args.data, args.queries, args.slow, args.seed)
        print(f"{r['map']:16s} {r['queries']:4d} {r['ours']:8.3f} {r['ours_plugin']:8.3f} {r['pyastar2d']:9.3f} "
              f"{r['pathfinding']:9.2f} {r['scipy']:8.2f} {r['pr']:8.1f} ({r['slow_queries']}) {r['heapq']:9.2f} | "
              f"{r['ratio_pyastar2d']:8.2f} {r['ratio_plugin_pyastar2d']:8.2f} {r['speedup_pr']:8.0f} "
              f"{r['speedup_heapq']:10.0f} {r['speedup_pathfinding']:8.0f} {r['worst_rel_error']:8.1e}")
        sys.stdout.flush()
    print("PR/ours, heapq/ours: medians over the first --slow queries of the same sample, ours on those queries.")


if __name__ == "__main__":
    main()
