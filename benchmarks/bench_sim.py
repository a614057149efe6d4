"""Simulator speed: ms per LIDAR scan and per depth frame against a per-ray peer, and whole runs.

    python benchmarks/bench_sim.py [--reps 20] [--runs 3] [--world straight-30] [--quick]

1. Sensors, on the same scene and pose (the robot 10 m into ``straight-30``, brackets, cables):
   - ours: ``sim.sensors.scan_ranges`` (720 beams: the scan plane cuts each triangle, segments are
     swept in angle) and ``sim.sensors.depth_image`` (240 x 320: scan-line z-buffer rasteriser);
   - peer: one ray per beam / per pixel against every triangle of the same culled chunks with the
     Moller-Trumbore test (numba, ``fastmath``), the textbook way to ray cast a mesh without a BVH.
   Both return the same ranges (the maximum difference is printed: the two are exact renderers).
2. Whole runs: the scripted centre-line driver down the 30 m trench (1 m to 29 m: 140 s of
   simulated time at 0.2 m/s) with every device on (trench-sim physics 200 Hz, ground truth
   50 Hz, fake-chassis 50 Hz, fake-lidar 720 beams 10 Hz, fake-imu 200 Hz, fake-env 1 Hz,
   fake-ir 160 x 120 2 Hz, fake-depth 240 x 320 at 30 Hz and at 10 Hz), no bag writing.
   Prints simulated seconds per wall second (median of ``--runs``) and per CPU second.

Timings are medians; the machine is shared, so the CPU-time figure is the steadier one.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import numba
import numpy as np
from trenchbot.core.messages import CameraIntrinsics, TrackCommand, stamp_of
from trenchbot.core.profile import RobotSpec
from trenchbot.sim.record import CentreLineDriver, build_devices
from trenchbot.sim.sensors import OPTICAL_IN_BODY, depth_image, scan_ranges
from trenchbot.sim.simulator import Simulation, default_intrinsics, scene_for
from trenchbot.sim.world import load_world


@numba.njit(cache=True, fastmath=True)
def _ray_mesh(tris: np.ndarray, ranges: np.ndarray, origin: np.ndarray, dirs: np.ndarray, out: np.ndarray) -> None:
    """Peer: nearest Moller-Trumbore hit of every ray (origin, dirs[k]) against every triangle."""
    for k in range(dirs.shape[0]):
        dx, dy, dz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        best = np.inf
        for r in range(ranges.shape[0]):
            for t in range(ranges[r, 0], ranges[r, 1]):
                e1x = tris[t, 1, 0] - tris[t, 0, 0]
                e1y = tris[t, 1, 1] - tris[t, 0, 1]
                e1z = tris[t, 1, 2] - tris[t, 0, 2]
                e2x = tris[t, 2, 0] - tris[t, 0, 0]
                e2y = tris[t, 2, 1] - tris[t, 0, 1]
                e2z = tris[t, 2, 2] - tris[t, 0, 2]
                px = dy * e2z - dz * e2y
                py = dz * e2x - dx * e2z
                pz = dx * e2y - dy * e2x
                det = e1x * px + e1y * py + e1z * pz
                if abs(det) < 1e-12:
                    continue
                inv = 1.0 / det
                sx = origin[0] - tris[t, 0, 0]
                sy = origin[1] - tris[t, 0, 1]
                sz = origin[2] - tris[t, 0, 2]
                u = (sx * px + sy * py + sz * pz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                qx = sy * e1z - sz * e1y
                qy = sz * e1x - sx * e1z
                qz = sx * e1y - sy * e1x
                v = (dx * qx + dy * qy + dz * qz) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                d = (e2x * qx + e2y * qy + e2z * qz) * inv
                if 0.0 < d < best:
                    best = d
        out[k] = best


def median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def bench_sensors(world: str, reps: int) -> None:
    scene = scene_for(load_world(world))
    robot = RobotSpec()
    sim = Simulation(scene.world, robot)
    pose = sim.rest_pose(10.0, 0.0, 0.0)
    lidar = robot.mount("lidar").transform()
    cam = robot.mount("depth").transform()
    k: CameraIntrinsics = default_intrinsics()

    # LIDAR: ours vs one Moller-Trumbore ray per beam over the same chunks
    origin, rot = pose.sensor(lidar)
    angles = -math.pi + np.arange(720) * 2 * math.pi / 720
    dirs = np.ascontiguousarray((rot @ np.vstack((np.cos(angles), np.sin(angles), np.zeros(720)))).T)
    chunks = scene.chunks_near(origin, 12.5)
    n_tris = int(sum(b - a for a, b in chunks))
    ours = scan_ranges(scene, pose, lidar, 0.0)
    peer = np.empty(720)
    _ray_mesh(scene.triangles, chunks, origin, dirs, peer)
    peer[peer > 12.0] = np.inf
    both = np.isfinite(ours) & np.isfinite(peer)
    t_ours = median_ms(lambda: scan_ranges(scene, pose, lidar, 0.0), reps)
    t_peer = median_ms(lambda: _ray_mesh(scene.triangles, chunks, origin, dirs, peer), max(3, reps // 4))
    print(f"LIDAR scan, 720 beams, {n_tris} triangles in range:")
    print(f"  ours (plane cut + angular sweep)  {t_ours:9.3f} ms")
    print(f"  peer (per-ray Moller-Trumbore)    {t_peer:9.3f} ms   ratio {t_peer / t_ours:7.1f}x")
    print(f"  same hits: {int((np.isfinite(ours) == np.isfinite(peer)).sum())}/720 beams, "
          f"max |difference| {np.max(np.abs(ours[both] - peer[both])):.2e} m")

    # depth: ours vs one ray per pixel
    depth, _, pos, rot_opt = depth_image(scene, pose, cam, k, 0.0)
    cols, rows = np.meshgrid(np.arange(k.width), np.arange(k.height))
    rays = np.stack(((cols - k.cx) / k.fx, (rows - k.cy) / k.fy, np.ones(cols.shape)), axis=-1).reshape(-1, 3)
    world_dirs = np.ascontiguousarray(rays @ rot_opt.T)
    forward = (pose.rotation() @ cam.attitude.as_matrix() @ OPTICAL_IN_BODY)[:, 2]
    chunks_d = scene.chunks_near(pos, 10.5, forward)
    n_tris_d = int(sum(b - a for a, b in chunks_d))
    t_ours_d = median_ms(lambda: depth_image(scene, pose, cam, k, 0.0), reps)
    hit = np.empty(world_dirs.shape[0])
    t0 = time.perf_counter()
    _ray_mesh(scene.triangles, chunks_d, pos, world_dirs, hit)  # compiled above
    t_peer_d = (time.perf_counter() - t0) * 1e3
    z_peer = (hit * np.ones(hit.size)).reshape(k.height, k.width)  # rays have unit z: t is the z-depth
    z_peer[z_peer > 10.0] = np.inf
    both = np.isfinite(depth) & np.isfinite(z_peer)
    print(f"depth frame, 240 x 320, {n_tris_d} triangles in the frustum's chunks:")
    print(f"  ours (scan-line z-buffer)         {t_ours_d:9.3f} ms")
    print(f"  peer (per-pixel Moller-Trumbore)  {t_peer_d:9.1f} ms   ratio {t_peer_d / t_ours_d:7.1f}x  (one run)")
    print(f"  same coverage: {(np.isfinite(depth) == np.isfinite(z_peer)).mean():.4%} of pixels, "
          f"median |difference| {np.median(np.abs(depth[both] - z_peer[both])):.2e} m, "
          f"99.9th percentile {np.percentile(np.abs(depth[both] - z_peer[both]), 99.9):.2e} m")


def run_once(world: str, depth_rate: float, seed: int = 0) -> tuple[float, float, float]:
    """(simulated s, wall s, cpu s) of the centre-line run with every device on."""
    _, sim_dev, chassis, devices = build_devices(world, seed=seed, depth_rate=depth_rate)
    sim = sim_dev.sim
    driver = CentreLineDriver(sim, speed=0.2, stop_margin=1.0)
    track = sim.robot.track_width
    t = 0.0
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    messages = 0
    while not driver.done and t < 400.0:
        t = round(t + 0.1, 10)
        for _, device in devices:
            for m in device.read(t):
                stamp_of(m)
                messages += 1
        chassis.send(TrackCommand.from_velocity(driver.command(t), track))
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    for _, device in devices:
        device.close()
    return t, wall, cpu


def bench_runs(world: str, runs: int) -> None:
    run_once(world, 10.0)  # warm-up: numba kernels, scene cache
    print(f"whole run, {world}, centre line 1 m -> 29 m at 0.2 m/s, every device on:")
    for rate in (30.0, 10.0):
        results = [run_once(world, rate, seed=i) for i in range(runs)]
        sim_s = statistics.median(r[0] for r in results)
        rt_wall = statistics.median(r[0] / r[1] for r in results)
        rt_cpu = statistics.median(r[0] / r[2] for r in results)
        print(f"  depth {rate:4.0f} Hz: {sim_s:6.1f} sim s, {rt_wall:6.1f} sim-s per wall-s, "
              f"{rt_cpu:6.1f} sim-s per CPU-s  (median of {runs})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--world", default="straight-30")
    parser.add_argument("--quick", action="store_true", help="sensors only, no whole runs")
    args = parser.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, numba {numba.__version__}, "
          f"load average {load:.1f}")
    bench_sensors(args.world, args.reps)
    if not args.quick:
        bench_runs(args.world, args.runs)


if __name__ == "__main__":
    main()
