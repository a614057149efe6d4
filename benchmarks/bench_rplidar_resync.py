"""RPLIDAR standard scans through stray bytes: how much of a revolution each decoded scan holds.

The fake RPLIDAR generates ``--revs`` revolutions of 200 nodes offline (``FakeRplidar.scan_bytes``)
with a random byte inserted before a byte with probability ``--rates``; the decoder and the
revolution assembler take the stream in 997-byte chunks, and ``scan_coverage`` compares every
decoded scan with the revolutions the fake recorded: the share of one revolution it holds, and
the points it holds that were never sent. One line per rate and seed.
"""

from __future__ import annotations

import argparse

from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar import revolution as rv
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar, scan_coverage


def run(rate: float, seed: int, revs: int) -> str:
    fake = FakeRplidar(seed=seed, stray_rate=rate)
    data = fake.scan_bytes(fake.samples_per_rev * revs)
    decoder = p.NodeDecoder()
    assembler = rv.RevolutionAssembler("start")
    scans = []
    for k in range(0, len(data), 997):
        scans += assembler.feed(decoder.feed(data[k : k + 997]), 0.0)
    cov = scan_coverage([s.as_json() for s in scans], fake.sent_revolutions())
    held = [c.best_fraction for c in cov]
    points = sum(c.points for c in cov)
    never = sum(c.never_sent for c in cov)
    return (f"stray {rate:.3f} seed {seed}: {len(cov)} scans, held min {min(held):.3f} mean {sum(held) / len(held):.3f}, "
            f"never-sent {never / max(points, 1):.4f} (worst scan {max(c.never_sent_fraction for c in cov):.4f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--revs", type=int, default=200)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--rates", type=float, nargs="+", default=[0.0, 0.001, 0.005, 0.01])
    args = ap.parse_args()
    for rate in args.rates:
        for seed in args.seeds:
            print(run(rate, seed, args.revs))


if __name__ == "__main__":
    main()
