"""SLAM benchmark on the MIT CSAIL CARMEN log: accuracy (Kümmerle relations) and time, ours vs peers.

Every method sees the same messages in one process: the replay device's scans and odometry are
fed straight to each SLAM plugin (no runtime in between), every ``add_scan`` is timed, and the
final optimisation is timed separately. Prints, per method: relations error (mean +- std),
whole-log wall and CPU time, per-scan median and 99th percentile, and the ratio of our per-scan
median to KISS-ICP's. Cartographer's figures (Hess et al. 2016, 6-core Xeon) are printed for reference.

    python benchmarks/bench_slam.py [--log PATH] [--relations PATH] [--methods adaptive,kiss-icp,...]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from trenchbot.core.context import RuntimeContext
from trenchbot.core.messages import LaserScan, WheelOdometry
from trenchbot.core.profile import load_profile
from trenchbot.plugins.sensors.replay.carmen import ReplayCarmen
from trenchbot.plugins.slam.adaptive import AdaptiveSlam, FixedKeyframeSlam
from trenchbot.plugins.slam.dead_reckoning import DeadReckoning
from trenchbot.plugins.slam.evaluation import read_relations, score_relations
from trenchbot.plugins.slam.kiss_icp_slam import KissIcpSlam

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "slam" / "mit-csail"
METHODS = {"adaptive": AdaptiveSlam, "fixed-keyframe": FixedKeyframeSlam, "kiss-icp": KissIcpSlam,
           "dead-reckoning": DeadReckoning}
CARTOGRAPHER = {"trans": "0.0319 +- 0.0363", "rot": "0.369 +- 0.365", "wall": 35.0}


def run(method: str, messages: list, offset: float, relations) -> dict:
    robot = load_profile("replay-carmen", validate_plugins=False).robot
    slam = METHODS[method]({}, context=RuntimeContext(robot=robot), instance_id=method)
    slam.setup()
    times = []
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for m in messages:
        if isinstance(m, LaserScan):
            t = time.perf_counter()
            slam.add_scan(m)
            times.append(time.perf_counter() - t)
        elif isinstance(m, WheelOdometry):
            slam.add_odometry(m)
    t = time.perf_counter()
    finish = getattr(slam, "finish", None)
    if callable(finish):
        finish()
    finish_s = time.perf_counter() - t
    traj = slam.trajectory()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    stamps = np.array([p.header.stamp for p in traj]) + offset
    poses = np.array([[p.pose.x, p.pose.y, p.pose.yaw] for p in traj])
    score = score_relations(stamps, poses, relations)
    slam.close()
    ms = np.array(times) * 1000
    return {"method": method, "score": score, "wall": wall, "cpu": cpu, "finish": finish_s,
            "median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "poses": len(traj),
            "metrics": slam.metrics()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=DATA / "mit-csail.clf")
    ap.add_argument("--relations", type=Path, default=DATA / "mit-csail.relations")
    ap.add_argument("--methods", default="adaptive,fixed-keyframe,kiss-icp,dead-reckoning")
    ap.add_argument("--warmup", action="store_true", help="run adaptive once first (numba compile/cache load)")
    args = ap.parse_args()
    device = ReplayCarmen({"path": str(args.log)}, context=RuntimeContext())
    device.setup()
    messages = list(device.read(1e12))
    relations = read_relations(args.relations)
    print(f"log {args.log.name}: {sum(isinstance(m, LaserScan) for m in messages)} scans, "
          f"{device.duration:.0f} s; {len(relations.t1)} relations; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} CPUs")
    if args.warmup:
        run("adaptive", messages[:200], device.time_offset, relations)
    rows = [run(m, messages, device.time_offset, relations) for m in args.methods.split(",")]
    header = f"{'method':<16}{'trans (m)':>20}{'rot (deg)':>18}{'wall s':>8}{'cpu s':>8}{'scan med ms':>12}{'p99 ms':>9}"
    print(header)
    print("-" * len(header))
    for r in rows:
        s = r["score"]
        print(f"{r['method']:<16}{s['trans_mean_m']:>10.4f} +- {s['trans_std_m']:<6.4f}"
              f"{s['rot_mean_deg']:>9.3f} +- {s['rot_std_deg']:<5.3f}{r['wall']:>8.1f}{r['cpu']:>8.1f}"
              f"{r['median_ms']:>12.2f}{r['p99_ms']:>9.1f}")
    print(f"{'cartographer':<16}{CARTOGRAPHER['trans']:>20}{CARTOGRAPHER['rot']:>18}{CARTOGRAPHER['wall']:>8.1f}"
          "   (Hess et al. 2016, 6-core Xeon E5-1650)")
    by = {r["method"]: r for r in rows}
    if "adaptive" in by and "kiss-icp" in by:
        print(f"per-scan median ratio adaptive / kiss-icp: {by['adaptive']['median_ms'] / by['kiss-icp']['median_ms']:.2f}")
    if "adaptive" in by:
        m = by["adaptive"]["metrics"]
        print(f"adaptive: {m['keyframes']} keyframes, {m['loop_closures']} loop closures, {m['failures']} failures, "
              f"final optimisation {by['adaptive']['finish']:.2f} s, poses {by['adaptive']['poses']}")


if __name__ == "__main__":
    main()
