"""DWA cycle time: trenchbot's ``dwa`` beside a PythonRobotics-style DWA, same inputs, one process.

The peer is PythonRobotics' ``dynamic_window_approach.py`` algorithm as published (a Python loop over
the sampled (v, w) pairs, a step-by-step ``motion`` rollout per pair, an obstacle cost vectorised over
the obstacle points per rollout, a circle robot), run on the same dynamic window (the same number of
samples), horizon, time step and obstacle points as ours. Ours also checks the rectangular body
outline, not a circle.

Scenes: a 1.2 m trench with walls as obstacle-layer cells (0.05 m) within 3 m, plus a box on the
path (the fusion's detour case); and the same with a raw 720-beam scan (points at LIDAR density).
Goal: under 10 ms per cycle (10 Hz on the robot's Jetson Nano).

    python benchmarks/bench_dwa.py [--cycles 200]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time

import numpy as np
from trenchbot.core.context import RuntimeContext
from trenchbot.core.kinds import ControlInput
from trenchbot.core.messages import Header, Path, Pose2D, VelocityCommand
from trenchbot.plugins.controllers.dwa import DwaController

# --------------------------------------------------------------------------- the peer (PythonRobotics style)


def pr_motion(x: np.ndarray, u: tuple[float, float], dt: float) -> np.ndarray:
    x = x.copy()
    x[2] += u[1] * dt
    x[0] += u[0] * math.cos(x[2]) * dt
    x[1] += u[0] * math.sin(x[2]) * dt
    x[3], x[4] = u
    return x


def pr_predict(x_init: np.ndarray, v: float, w: float, predict_time: float, dt: float) -> np.ndarray:
    x = np.array(x_init)
    traj = np.array(x)
    t = 0.0
    while t <= predict_time:
        x = pr_motion(x, (v, w), dt)
        traj = np.vstack((traj, x))
        t += dt
    return traj


def pr_obstacle_cost(traj: np.ndarray, ob: np.ndarray, radius: float) -> float:
    dx = traj[:, 0] - ob[:, 0][:, None]
    dy = traj[:, 1] - ob[:, 1][:, None]
    r = np.hypot(dx, dy)
    if np.array(r <= radius).any():
        return float("inf")
    return 1.0 / np.min(r)


def pr_dwa(x: np.ndarray, goal: np.ndarray, ob: np.ndarray, vs: np.ndarray, ws: np.ndarray,
           predict_time: float, dt: float, radius: float) -> tuple[float, float]:
    best, best_u = float("inf"), (0.0, 0.0)
    for v in vs:
        for w in ws:
            traj = pr_predict(x, v, w, predict_time, dt)
            dxg, dyg = goal[0] - traj[-1, 0], goal[1] - traj[-1, 1]
            heading = abs(math.atan2(math.sin(math.atan2(dyg, dxg) - traj[-1, 2]),
                                     math.cos(math.atan2(dyg, dxg) - traj[-1, 2])))
            cost = 0.15 * heading + 1.0 * (0.2 - traj[-1, 3]) + 1.0 * pr_obstacle_cost(traj, ob, radius)
            if cost < best:
                best, best_u = cost, (float(v), float(w))
    return best_u


# --------------------------------------------------------------------------- scenes


def trench_cells() -> np.ndarray:
    xs = np.arange(-3.0, 3.0, 0.05) + 0.025
    walls = np.vstack((np.column_stack((xs, np.full_like(xs, 0.575))), np.column_stack((xs, np.full_like(xs, -0.575)))))
    box = np.array([[x, y] for x in (1.475, 1.525) for y in np.arange(-0.375, -0.05, 0.05)])
    return np.vstack((walls, box))


def trench_scan_points() -> np.ndarray:
    angles = -math.pi + np.arange(720) * 2 * math.pi / 720
    s, c = np.sin(angles), np.cos(angles)
    with np.errstate(divide="ignore"):
        r = np.minimum(np.where(s > 1e-9, 0.6 / s, np.inf), np.where(s < -1e-9, -0.6 / s, np.inf))
    box = (c > 0) & (np.abs(np.tan(angles) * 1.45 + 0.2) <= 0.2)
    r[box] = np.minimum(r[box], 1.45 / c[box])
    pts = np.column_stack((r * c, r * s))
    pts = pts[np.isfinite(r) & (r <= 12.0)]
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= 3.0]


def median_ms(fn, cycles: int) -> float:
    fn()
    times = []
    for _ in range(cycles):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=200)
    parser.add_argument("--peer-cycles", type=int, default=10)
    args = parser.parse_args()

    dwa = DwaController({}, context=RuntimeContext())
    dwa.setup()
    path = Path(Header(0.0, "map"), np.array([[0.0, 0.0], [3.0, 0.0]]))
    pose, vel = Pose2D(0.0, 0.0, 0.0), VelocityCommand(0.0, 0.15, 0.0)
    samples = dwa.window(vel.linear, vel.angular)
    vs = np.unique(samples[:, 0])
    ws = np.unique(samples[:, 1])
    c = dwa.config
    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}")
    print(f"window: {len(samples)} samples ({len(vs)} v x {len(ws)} w), horizon {c.predict_time} s, dt {c.sim_dt} s")
    print(f"{'scene':<28}{'points':>8}{'trenchbot dwa (ms)':>20}{'PythonRobotics-style (ms)':>28}{'ratio':>8}")
    for name, obstacles in (("trench, layer cells + box", trench_cells()), ("trench, raw 720-beam scan", trench_scan_points())):
        inputs = ControlInput(0.0, pose, vel, path, None, obstacles)
        ours = median_ms(lambda inputs=inputs: dwa.compute(inputs), args.cycles)
        state = np.array([pose.x, pose.y, pose.yaw, vel.linear, vel.angular])
        peer = median_ms(
            lambda obstacles=obstacles, state=state: pr_dwa(state, np.array([3.0, 0.0]), obstacles, vs, ws, c.predict_time,
                                               c.sim_dt, math.hypot(0.25, 0.15)),
            args.peer_cycles,
        )
        print(f"{name:<28}{len(obstacles):>8}{ours:>20.2f}{peer:>28.1f}{peer / ours:>7.0f}x")
    print("goal: < 10 ms per cycle")


if __name__ == "__main__":
    main()
