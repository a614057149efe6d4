"""Depth -> pseudo-laser and scan fusion speed, per 240 x 320 frame, against peers in one process.

    python benchmarks/bench_perception.py [--reps 300] [--seed 0]

Input: one noisy 240 x 320 depth frame and one LIDAR scan from the simulator (``straight-30``
with a hanging cable added, robot resting on the floor), or the tests' analytic renderer when
``trenchbot.sim`` is absent. Timed, each the median over ``--reps`` calls on the same frame:

- ours: ``pseudo-laser-paper`` and ``pseudo-laser-geometric`` (whole plugin call ``convert``:
  band / back-projection, binning, the LaserScan; the geometric variant also with its default
  ``registration_scan``, whole ``process``: both scans), ``scan-fusion`` (``fuse``: LIDAR to base
  frame, eq. 9, provenance, the FusedScan; with a registration scan it runs twice per LIDAR scan);
- peer: the ROS ``depthimage_to_laserscan`` algorithm (ros-perception/depthimage_to_laserscan,
  ``DepthImageToLaserScan::convert``: the nearest range per column over ``scan_height`` centre
  rows, angle ``atan2(-x, z)``, binned to the output increment), ported to vectorised numpy, as the
  most used tool for this job; it has no height gating or base-frame transform, so it does less;
- the geometric variant in plain numpy (no numba: the "before" point);
- eq. 9 as a per-slot Python loop (the direct port of the paper's description).

Prints medians in ms and ratios, and the 2 ms goal (depth must never limit the 10 Hz LIDAR loop).
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "perception"))

from trenchbot.core.context import RuntimeContext  # noqa: E402
from trenchbot.core.messages import Attitude, AttitudeEstimate, DepthImage, Header, LaserScan  # noqa: E402
from trenchbot.plugins.perception.pseudo_laser_common import valid_depth_mask  # noqa: E402
from trenchbot.plugins.perception.pseudo_laser_geometric import (  # noqa: E402
    PseudoLaserGeometric,
    level_from_optical,
)
from trenchbot.plugins.perception.pseudo_laser_paper import PseudoLaserPaper  # noqa: E402
from trenchbot.plugins.perception.scan_fusion import ScanFusion  # noqa: E402
from trenchbot.plugins.perception.scan_layout import SlotLayout  # noqa: E402


def frames(seed: int) -> tuple[DepthImage, LaserScan, float, float, str]:
    """(depth, lidar scan, roll, pitch, source description)."""
    try:
        from trenchbot.sim.simulator import snapshot
        from trenchbot.sim.world import load_world

        world = load_world("straight-30").model_copy(deep=True)
        data = world.model_dump()
        data["hanging_cables"] = [{"at": 6.0, "height": 0.25, "sag": 0.05, "diameter": 0.03}]
        world = type(world).model_validate(data)
        snap = snapshot(world, 5.05, 0.0, 0.0, noise=True, seed=seed)
        return snap.depth, snap.scan, snap.pose.roll, snap.pose.pitch, "simulator straight-30 + hanging cable, noisy"
    except ImportError:
        from perception_scenes import Box, Cable, Scene, render_depth

        scene = Scene(boxes=[Box((3.0, -1.0, 0.0), (3.2, 1.0, 1.5))], cables=[Cable(0.95, 0.25, 0.015)])
        depth = render_depth(scene)
        inc = 2 * math.pi / 720
        scan = LaserScan(Header(0.0, "laser"), -math.pi, math.pi - inc, inc, 1e-4, 0.1, 0.15, 12.0,
                         np.full(720, 3.0, dtype=np.float32))
        return depth, scan, 0.0, 0.0, "analytic renderer (trenchbot.sim absent)"


# --------------------------------------------------------------------------- peers


def ros_depthimage_to_laserscan(image: DepthImage, scan_height: int = 1, out_inc: float = 2 * math.pi / 720,
                                range_min: float = 0.45, range_max: float = 10.0) -> np.ndarray:
    """ros-perception/depthimage_to_laserscan ``convert`` (vectorised): nearest range per column.

    Rows ``cy - scan_height/2 .. + scan_height/2``; per pixel ``x = (u - cx) z / fx``,
    ``r = sqrt(x^2 + z^2)``, angle ``atan2(-x, z)``; ``index = (angle - angle_min) / inc``; keep the
    smaller range (``use_point`` keeps the nearest finite one).
    """
    k = image.intrinsics
    offset = int(k.cy - scan_height / 2)
    rows = image.depth[offset:offset + scan_height]
    u = np.arange(k.width) - k.cx
    z = rows.astype(np.float64)
    x = u * z / k.fx
    r = np.hypot(x, z)
    angle = np.arctan2(-x, z)
    half = math.atan(max(k.cx, k.width - 1 - k.cx) / k.fx)  # angle_max = -angle_min
    ranges = np.full(round(2 * half / out_inc) + 1, np.inf)
    ok = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    idx = np.rint((angle[ok] + half) / out_inc).astype(np.int64)
    np.minimum.at(ranges, np.clip(idx, 0, ranges.size - 1), r[ok])
    return ranges


def geometric_numpy(image: DepthImage, mount_matrix: np.ndarray, roll: float, pitch: float, h_min: float,
                    h_max: float, layout: SlotLayout) -> np.ndarray:
    """The geometric variant without numba: back-project, level, gate, bin (np.minimum.at)."""
    k = image.intrinsics
    rot, trans = level_from_optical(mount_matrix, roll, pitch)
    z = image.depth
    ok = valid_depth_mask(z, image.range_min, image.range_max)
    rows, cols = np.nonzero(ok)
    zz = z[rows, cols].astype(np.float64)
    pts = np.stack([(cols - k.cx) / k.fx * zz, (rows - k.cy) / k.fy * zz, zz])
    level = rot @ pts + trans[:, None]
    keep = (level[2] >= h_min) & (level[2] <= h_max)
    x, y = level[0, keep], level[1, keep]
    out = np.full(layout.count, np.inf)
    np.minimum.at(out, layout.index(np.arctan2(y, x)), np.hypot(x, y))
    out[~np.isfinite(out)] = np.nan
    return out


def fusion_python_loop(lidar: np.ndarray, depth: np.ndarray, margin: float = 0.05) -> tuple[list[float], list[int]]:
    out, src = [], []
    for lr, dr in zip(lidar.tolist(), depth.tolist(), strict=True):
        lid_ok, dep_ok = math.isfinite(lr), math.isfinite(dr)
        if dep_ok and (not lid_ok or lr - dr > margin):
            out.append(dr)
            src.append(2)
        elif lid_ok:
            out.append(lr)
            src.append(1)
        else:
            out.append(math.nan)
            src.append(0)
    return out, src


# --------------------------------------------------------------------------- timing


def median_ms(fn: Callable[[], Any], reps: int) -> float:
    fn()  # warm-up (numba compile, caches)
    samples = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    depth, lidar, roll, pitch, source = frames(args.seed)
    ctx = RuntimeContext()
    paper = PseudoLaserPaper({}, context=ctx)
    geo = PseudoLaserGeometric({"registration_scan": False}, context=ctx)
    geo_ray = PseudoLaserGeometric({"slot_sampling": "ray", "gate_sigmas": 5}, context=ctx)
    geo_both = PseudoLaserGeometric({}, context=ctx)  # the default: obstacle scan + registration scan
    fusion = ScanFusion({}, context=ctx)
    for stage in (paper, geo, geo_ray, geo_both, fusion):
        stage.setup()
    att = AttitudeEstimate(Header(depth.header.stamp, "base_link"), Attitude(roll, pitch), 0.0)
    paper.process(att)
    geo.process(att)
    geo_ray.process(att)
    geo_both.process(att)
    pseudo = paper.convert(depth)
    layout = SlotLayout()
    mount = geo.mount.transform().as_matrix()
    h_min, h_max = geo.step_height, geo.top_height + geo.config.top_margin
    lidar_slots = np.where(lidar.valid_mask, lidar.ranges, np.nan)
    pseudo_slots = pseudo.ranges.copy()

    # Same answer check before timing: the numpy port of the geometric variant equals the kernel.
    a = geo.convert(depth)
    b = geometric_numpy(depth, mount, roll, pitch, h_min, h_max, layout)
    assert np.allclose(a.ranges, b, atol=1e-4, equal_nan=True), "geometric numpy port disagrees with the kernel"
    obstacle_scan, registration_scan = geo_both.process(depth)
    assert np.array_equal(obstacle_scan.ranges, a.ranges, equal_nan=True), "registration_scan changed the obstacle scan"
    assert np.array_equal(registration_scan.ranges, geo_ray.convert(depth).ranges, equal_nan=True)

    rows = [
        ("pseudo-laser-paper (ours)", lambda: paper.convert(depth)),
        ("pseudo-laser-geometric, obstacle scan only (ours, numba)", lambda: geo.convert(depth)),
        ("geometric, slot_sampling ray + gate_sigmas 5 (ours, option)", lambda: geo_ray.convert(depth)),
        ("geometric default: obstacle + registration scan (ours)", lambda: geo_both.process(depth)),
        ("geometric in plain numpy (before numba)",
         lambda: geometric_numpy(depth, mount, roll, pitch, h_min, h_max, layout)),
        ("ROS depthimage_to_laserscan, 1 row (peer)", lambda: ros_depthimage_to_laserscan(depth, 1)),
        ("ROS depthimage_to_laserscan, 100 rows (peer)", lambda: ros_depthimage_to_laserscan(depth, 100)),
        ("scan-fusion (ours)", lambda: fusion.fuse(lidar, pseudo)),
        ("eq. 9 as a Python loop (peer)", lambda: fusion_python_loop(lidar_slots, pseudo_slots)),
    ]
    results = {name: median_ms(fn, args.reps) for name, fn in rows}
    print(f"input: {source}; depth {depth.depth.shape[0]} x {depth.depth.shape[1]}, "
          f"{int(valid_depth_mask(depth.depth, depth.range_min, depth.range_max).sum())} valid pixels")
    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}, "
          f"numpy {np.__version__}; median of {args.reps} calls")
    width = max(len(n) for n in results)
    for name, ms in results.items():
        print(f"  {name:<{width}}  {ms:8.3f} ms")
    paper_ms = results["pseudo-laser-paper (ours)"]
    geo_ms = results["pseudo-laser-geometric, obstacle scan only (ours, numba)"]
    fuse_ms = results["scan-fusion (ours)"]
    ros100 = results["ROS depthimage_to_laserscan, 100 rows (peer)"]
    print("ratios:")
    print(f"  geometric numpy / numba                 {results['geometric in plain numpy (before numba)'] / geo_ms:6.1f}x")
    ray = results["geometric, slot_sampling ray + gate_sigmas 5 (ours, option)"]
    print(f"  geometric ray + gate / nearest          {ray / geo_ms:6.2f}x")
    both = results["geometric default: obstacle + registration scan (ours)"]
    print(f"  geometric default (+ registration) / obstacle scan only {both / geo_ms:6.2f}x")
    print(f"  ROS d2l 100 rows / paper variant        {ros100 / paper_ms:6.1f}x")
    print(f"  ROS d2l 100 rows / geometric variant    {ros100 / geo_ms:6.1f}x")
    print(f"  eq. 9 Python loop / scan-fusion         {results['eq. 9 as a Python loop (peer)'] / fuse_ms:6.1f}x")
    for name, ms in (("paper + fusion", paper_ms + fuse_ms), ("geometric (default) + 2 fusions", both + 2 * fuse_ms)):
        verdict = "meets" if ms < 2.0 else "MISSES"
        print(f"  {name:<20} {ms:6.3f} ms per frame: {verdict} the 2 ms goal")


if __name__ == "__main__":
    main()
