"""RPLIDAR standard scans under stray and corrupted bytes: resynchronisation and plausibility.

The fake records every node it sent, so each decoded scan is compared point for point with the
revolutions that went out (``scan_coverage``): the share of one revolution a scan holds, and how
many of its points were never sent. Standard nodes have only two check bits; without the
plausibility rules a stray byte fakes start flags, so revolutions split and garbage points appear.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.plugins.sensors.probe import probe_lidar
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar, ScanCoverage, scan_coverage, write_sent_record
from trenchbot.plugins.sensors.rplidar.revolution import RevolutionAssembler

REVS = 60


def decode(data: bytes, chunk: int = 997) -> list[dict[str, Any]]:
    decoder = p.NodeDecoder()
    assembler = RevolutionAssembler("start")
    revs = []
    for k in range(0, len(data), chunk):
        revs += assembler.feed(decoder.feed(data[k : k + chunk]), 0.0)
    return [r.as_json() for r in revs]


def coverage(seed: int, stray_rate: float, revs: int = REVS, **kwargs: Any) -> tuple[list[ScanCoverage], int]:
    fake = FakeRplidar(seed=seed, stray_rate=stray_rate, **kwargs)
    data = fake.scan_bytes(fake.samples_per_rev * revs)
    sent = fake.sent_revolutions()
    return scan_coverage(decode(data), sent), len(sent)


@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_a_clean_stream_gives_every_revolution_whole(seed: int) -> None:
    cov, sent = coverage(seed, 0.0, revs=20)
    assert len(cov) == sent - 1  # the last revolution closes when the next one starts
    assert [c.best_revolution for c in cov] == list(range(sent - 1))
    assert all(c.best_fraction == 1.0 and c.never_sent == 0 for c in cov)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 11])
def test_with_half_a_percent_stray_bytes_each_scan_holds_90_percent_of_one_revolution(seed: int) -> None:
    """The issue's figure: 0.5 % stray bytes. Fails with the SDK's check bits alone (held min 0, split turns)."""
    cov, sent = coverage(seed, 0.005)
    held = [c.best_fraction for c in cov]
    assert min(held) >= 0.90, sorted(held)[:5]
    assert sum(c.never_sent for c in cov) <= 0.01 * sum(c.points for c in cov)
    assert max(c.never_sent_fraction for c in cov) <= 0.02
    revolutions = [c.best_revolution for c in cov]
    assert len(set(revolutions)) == len(revolutions) >= sent - 2  # one scan per revolution, none split


@pytest.mark.parametrize(("rate", "held_min", "held_mean"), [(0.001, 0.95, 0.99), (0.01, 0.80, 0.93)])
def test_other_stray_rates(rate: float, held_min: float, held_mean: float) -> None:
    for seed in (4, 5):
        cov, _ = coverage(seed, rate)
        held = [c.best_fraction for c in cov]
        assert min(held) >= held_min and np.mean(held) >= held_mean
        assert sum(c.never_sent for c in cov) <= 0.01 * sum(c.points for c in cov)


def test_a_denser_scan_resynchronises_too() -> None:
    """400 nodes per turn (0.9 degrees), as an A2 at 10 Hz in standard mode."""
    cov, _ = coverage(6, 0.005, revs=30, samples_per_rev=400)
    assert min(c.best_fraction for c in cov) >= 0.90
    assert sum(c.never_sent for c in cov) <= 0.01 * sum(c.points for c in cov)


def nodes(angles_deg: list[float], *, start_at: int = 0) -> list[bytes]:
    return [p.encode_node(k == start_at, 20, round(a * 64) % (360 * 64), 4000 + 4 * k) for k, a in enumerate(angles_deg)]


def test_a_start_flag_away_from_the_wrap_is_a_corrupted_node() -> None:
    turn = [0.5 + 1.8 * k for k in range(200)]
    stream = nodes(turn) + nodes(turn)
    forged = bytearray(stream[100])
    forged[0] = (forged[0] & ~0b11) | 0b01  # S set, !S clear: a start flag at 180 degrees
    stream[100] = bytes(forged)
    decoder = p.NodeDecoder()
    out = decoder.feed(b"".join(stream)) + decoder.flush()
    assert decoder.false_starts >= 1
    assert all(not m.start or m.angle_deg < 10 for m in out)
    revs = RevolutionAssembler("start").feed(out, 0.0)
    assert len(revs) == 1  # no split at the forged flag
    assert 198 <= len(revs[0].angles_deg) <= 199  # the first turn, less the forged node (and maybe its neighbour)


def test_a_lost_start_node_still_ends_the_revolution_at_the_wrap() -> None:
    turn = [0.5 + 1.8 * k for k in range(200)]
    stream = nodes(turn) + nodes(turn)[1:] + nodes(turn)  # the second turn's start node is lost
    decoder = p.NodeDecoder()
    revs = RevolutionAssembler("start").feed(decoder.feed(b"".join(stream)), 0.0)
    assert [len(r.angles_deg) for r in revs] == [200, 199]
    assert revs[1].angles_deg[0] == pytest.approx(2.3, abs=1 / 64)


def test_angles_of_360_degrees_or_more_are_refused() -> None:
    good = nodes([0.5 + 1.8 * k for k in range(10)])
    bad = p.encode_node(False, 20, 400 * 64, 4000)  # 400 degrees: 15 bits allow it, no lidar sends it
    decoder = p.NodeDecoder()
    out = decoder.feed(b"".join(good[:5]) + bad + b"".join(good[5:])) + decoder.flush()
    assert all(m.angle_deg < 360 for m in out)
    assert 9 <= len(out) <= 10  # the good nodes, but maybe the one before the bad node (its successor does not fit)


@pytest.mark.parametrize("seed", [0, 1])
def test_chunking_does_not_change_what_is_decoded(seed: int) -> None:
    fake = FakeRplidar(seed=seed, stray_rate=0.005)
    data = fake.scan_bytes(2000)
    whole = p.NodeDecoder()
    reference = whole.feed(data) + whole.flush()
    rng = np.random.default_rng(seed)
    decoder = p.NodeDecoder()
    out: list[p.Measurement] = []
    k = 0
    while k < len(data):
        step = int(rng.integers(1, 40))
        out += decoder.feed(data[k : k + step])
        k += step
    assert out + decoder.flush() == reference


def test_bad_decoder_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="max_step_deg"):
        p.NodeDecoder(max_step_deg=0)
    with pytest.raises(ValueError, match="forget_after_bytes"):
        p.NodeDecoder(forget_after_bytes=-1)


FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(data=st.binary(max_size=3000), sizes=st.lists(st.integers(1, 64), min_size=1, max_size=20))
def test_arbitrary_bytes_decode_to_in_range_nodes_or_nothing(data: bytes, sizes: list[int]) -> None:
    decoder = p.NodeDecoder()
    out: list[p.Measurement] = []
    k = 0
    t0 = time.process_time()
    while k < len(data):
        step = sizes[k % len(sizes)]
        out += decoder.feed(data[k : k + step])
        k += step
    out += decoder.flush()
    assert time.process_time() - t0 < 2.0
    assert len(out) <= len(data) // p.NODE_SIZE
    for m in out:
        assert 0 <= m.angle_deg < 360 and 0 <= m.distance_mm < 16384 and 0 <= m.quality < 64
    revs = RevolutionAssembler("start").feed(out, 0.0)
    assert sum(len(r.angles_deg) for r in revs) <= len(out)


@FUZZ
@given(seed=st.integers(0, 2**16), strays=st.lists(st.tuples(st.integers(0, 4999), st.integers(0, 255)), max_size=8))
def test_a_few_stray_bytes_cost_a_few_nodes_and_add_none(seed: int, strays: list[tuple[int, int]]) -> None:
    rng = np.random.default_rng(seed)
    angles = (0.3 + np.cumsum(rng.uniform(0.8, 2.4, 1000))) % 360.0
    sent = [(False, int(rng.integers(1, 64)), round(a * 64) % (360 * 64), int(rng.integers(600, 48000))) for a in angles]
    stream = bytearray(b"".join(p.encode_node(*n) for n in sent))
    for pos, value in sorted(strays, reverse=True):
        stream.insert(pos, value)
    decoder = p.NodeDecoder()
    out = decoder.feed(bytes(stream)) + decoder.flush()
    got = [(m.start, m.quality, round(m.angle_deg * 64), round(m.distance_mm * 4)) for m in out]
    never_sent = set(got) - set(sent)
    assert len(never_sent) <= len(strays)  # at worst one wrong node per stray byte
    assert len(out) >= len(sent) - 3 * len(strays) - 1


def test_probe_lidar_prints_the_coverage_of_each_scan(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    fake = FakeRplidar(seed=3, speedup=5, stray_rate=0.005).start()
    record = tmp_path / "sent.jsonl"
    done = threading.Event()

    def keep_record() -> None:  # what ``probe fake lidar --record`` does in its own process
        while not done.is_set():
            write_sent_record(tmp_path / "partial", fake.complete_revolutions())
            (tmp_path / "partial").replace(record)
            done.wait(0.05)

    writer = threading.Thread(target=keep_record, daemon=True)
    writer.start()
    try:
        probe_lidar(fake.port, scans=8, spinup=0.0, timeout=5.0, against=str(record))
    finally:
        done.set()
        writer.join(2.0)
        fake.stop()
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line.get("scan") for line in lines[:-1]] == list(range(8)) and lines[-1]["scans"] == 8
    assert all(line["held"] >= 0.9 and line["never_sent_fraction"] <= 0.02 for line in lines[:-1]), lines
    assert lines[-1]["held_min"] >= 0.9
