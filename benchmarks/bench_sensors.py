"""RPLIDAR stream decoding and scan conversion speed, ours against the PyPI ``rplidar`` 0.9.2 decoder.

    python benchmarks/bench_sensors.py [--revs 200] [--reps 5] [--seed 0]

Input: ``--revs`` revolutions of 200 standard nodes (an A2 in standard mode at 10 Hz sends 2000
nodes/s), encoded by our codec. Timed, each the median of ``--reps`` runs on the same bytes:

- ours: ``NodeDecoder.feed`` on the whole stream (resynchronising decoder);
- peer: ``rplidar._process_scan`` (SkoltechRobotics, PyPI 0.9.2) called per 5-byte node, as its
  ``iter_measurments`` does, skipped when the package is absent; its outputs are cross-checked;
- ours: ``CapsuleDecoder.feed`` on the same samples as legacy express capsules;
- ours: ``revolution_to_scan`` (REP-103, mount transform, 720-slot binning) per revolution.

Prints medians, per-node costs, the share of one core at the A2's real data rate, and the ratio.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.revolution import RevolutionAssembler, revolution_to_scan


def median_s(fn: Callable[[], object], reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--revs", type=int, default=200)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    n = 200 * args.revs
    angles = (np.arange(n) % 200) * (360 * 64 // 200) + rng.integers(0, 60, n)
    dists = rng.integers(600, 48000, n)
    quality = rng.integers(0, 64, n)
    stream = b"".join(p.encode_node(i % 200 == 0, int(q), int(a), int(d)) for i, (q, a, d) in
                      enumerate(zip(quality, angles, dists, strict=True)))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"input: {args.revs} revolutions x 200 nodes = {n} nodes, {len(stream)} bytes; median of {args.reps}")

    ours = median_s(lambda: p.NodeDecoder().feed(stream), args.reps)
    print(f"ours  NodeDecoder.feed          {ours * 1e3:8.1f} ms  {ours / n * 1e6:6.2f} us/node  "
          f"{ours / n * 2000 * 100:5.2f} % of a core at 2000 nodes/s")
    try:
        import rplidar

        nodes = [stream[i : i + 5] for i in range(0, len(stream), 5)]
        peer = median_s(lambda: [rplidar._process_scan(raw) for raw in nodes], args.reps)
        decoder = p.NodeDecoder()
        mine = decoder.feed(stream) + decoder.flush()  # the last node waits for a successor
        theirs = [rplidar._process_scan(raw) for raw in nodes]
        agree = all((m.start, m.quality, m.angle_deg, m.distance_mm) == t for m, t in zip(mine, theirs, strict=True))
        print(f"peer  rplidar._process_scan     {peer * 1e3:8.1f} ms  {peer / n * 1e6:6.2f} us/node  "
              f"(outputs agree: {agree}); ours/peer = {ours / peer:.2f}")
    except ImportError:
        print("peer  rplidar 0.9.2 not installed (pip install rplidar==0.9.2): skipped")

    caps = []
    for k in range(n // 32):
        caps.append(p.encode_capsule(int((k * 30 * 64) % (360 * 64)), [int(d) // 4 for d in dists[32 * k : 32 * k + 32]],
                                     start=k == 0))
    cap_stream = b"".join(caps)
    express = median_s(lambda: p.CapsuleDecoder().feed(cap_stream), args.reps)
    print(f"ours  CapsuleDecoder.feed       {express * 1e3:8.1f} ms  {express / n * 1e6:6.2f} us/sample")

    revs = RevolutionAssembler("start").feed(p.NodeDecoder().feed(stream), 0.0)
    conv = median_s(lambda: [revolution_to_scan(r, stamp=0.0, scan_time=0.1, mount_xy=(0.1, 0.0)) for r in revs],
                    args.reps)
    print(f"ours  revolution_to_scan        {conv / len(revs) * 1e3:8.3f} ms per revolution "
          f"({conv / len(revs) * 10 * 100:.2f} % of a core at 10 Hz)")


if __name__ == "__main__":
    main()
