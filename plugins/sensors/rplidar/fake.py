"""A fake RPLIDAR A2 on a pseudo-terminal, speaking the real protocol byte for byte.

It answers GET_INFO, GET_HEALTH, GET_SAMPLERATE, GET_ACC_BOARD_FLAG, RESET (with boot text, as
A2 units print one), SET_MOTOR_PWM, STOP, SCAN / FORCE_SCAN (standard nodes, S flag on the first
node of every revolution) and legacy EXPRESS_SCAN (84-byte capsules, S flag on the first capsule
only, every angle offset 0 so all decoders agree; hardware.md 1.6). Like the real unit it ignores
requests other than STOP / RESET while it scans, streams nothing while the motor is stopped
(PWM 0), and paces its output at the configured sample rate (times ``speedup``).

Everything it sends is recorded per revolution in :attr:`FakeRplidar.revolutions`, so a test can
compare what a driver or ``trenchbot probe lidar`` decoded with exactly what was sent
(:func:`scan_coverage`); nodes that a fault keeps from the host (silence, freeze, disconnect) are
not recorded. Faults: the rates of :class:`~trenchbot.plugins.sensors.pty_fake.Faults` (``stray_rate``
inserts random bytes, the line noise that fakes start flags in standard scans) and the ``faults``
schedule; a ``freeze`` repeats the last revolution's nodes or capsules.
"""

from __future__ import annotations

import json
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.errors import ConfigError
from trenchbot.core.faults import FAULTS_DESCRIPTION, Faults, FaultSpec
from trenchbot.plugins.sensors.pty_fake import DriverWithOwnFake, PtyFake
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.revolution import Revolution

BOOT_TEXT = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc9, HW Ver 2\r\nModel: 40\r\n"

#: clockwise device angles (deg) -> distance (mm, 0 = no return)
Scene = Callable[[np.ndarray], np.ndarray]


def corridor_scene(width_m: float = 1.0, offset_m: float = 0.0, range_max_m: float = 12.0) -> Scene:
    """A straight corridor along the lidar's 0-degree axis, walls at y = offset +- width / 2 (needs |offset| < width / 2)."""

    def scene(angles_deg: np.ndarray) -> np.ndarray:
        a = -np.radians(angles_deg)  # counter-clockwise in the lidar frame
        s = np.sin(a)
        with np.errstate(divide="ignore"):
            left = np.where(s > 1e-9, (offset_m + width_m / 2) / s, np.inf)
            right = np.where(s < -1e-9, (offset_m - width_m / 2) / s, np.inf)
        r = np.minimum(left, right)
        mm = np.where(r <= range_max_m, r * 1000.0, 0.0)
        return np.asarray(mm)

    return scene


@dataclass
class SentRevolution:
    """What the fake sent for one revolution, in protocol units."""

    angles_deg: list[float] = field(default_factory=list)
    distances_mm: list[float] = field(default_factory=list)
    qualities: list[int] = field(default_factory=list)

    def as_json(self) -> dict[str, list[float] | list[int]]:
        rev = Revolution(
            np.array(self.angles_deg, dtype=np.float64),
            np.array(self.distances_mm, dtype=np.float64),
            np.array(self.qualities, dtype=np.int64),
            0.0,
            0.0,
        )
        return rev.as_json()


class FakeRplidar(PtyFake):
    """RPLIDAR A2M8 simulator on a pty (see the module docstring)."""

    what = "fake RPLIDAR"

    def __init__(
        self,
        *,
        link: str | Path | None = None,
        seed: int = 0,
        scene: Scene | None = None,
        rev_hz: float = 10.0,
        samples_per_rev: int = 200,
        capsules_per_rev: int = 12,
        speedup: float = 1.0,
        dropout: float = 0.03,
        noise_mm: float = 3.0,
        info: p.DeviceInfo | None = None,
        health: p.Health | None = None,
        reset_clears_error: bool = True,
        pwm_supported: bool = True,
        motor_required: bool = True,
        faults: Iterable[FaultSpec | Mapping[str, Any]] | None = None,
        stray_rate: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(link=link, seed=seed, tick_s=0.002, faults=faults, clock=clock)
        self.set_freeze_frames(max(samples_per_rev, capsules_per_rev))
        self.faults.stray_rate = stray_rate
        self.scene = scene or corridor_scene()
        self.rev_hz = rev_hz
        self.samples_per_rev = samples_per_rev
        self.capsules_per_rev = capsules_per_rev
        self.speedup = speedup
        self.dropout = dropout
        self.noise_mm = noise_mm
        self.info = info or p.DeviceInfo(0x28, 1, 29, 2, bytes(range(0x10, 0x20)))
        self.power_on_health = health or p.Health(p.STATUS_OK, 0)
        self.reset_clears_error = reset_clears_error
        self.pwm_supported = pwm_supported
        self.motor_required = motor_required
        self.revolutions: list[SentRevolution] = []
        self.requests: list[p.Request] = []
        self.pwm_history: list[int] = []
        self.resets = 0

    # ------------------------------------------------------------------ state

    def on_plug(self) -> None:
        self._decoder = p.RequestDecoder()
        self.health = self.power_on_health
        self.motor_pwm = 0
        self.mode: str | None = None
        self._t0 = 0.0
        self._sent = 0  # nodes or capsules sent in this scan
        self._capsule_plan: list[tuple[int, list[int]]] = []  # (start_q6, distances) planned ahead
        self._rev_offset_q6 = 0
        self._pending_rev: SentRevolution | None = None
        self._node_plan: tuple[list[int], list[int], list[int]] = ([], [], [])

    @property
    def scanning(self) -> bool:
        return self.mode is not None

    @property
    def motor_running(self) -> bool:
        return self.motor_pwm > 0 or not self.motor_required

    def complete_revolutions(self) -> list[SentRevolution]:
        """Revolutions whose every point has been sent (a revolution closes when the next one begins)."""
        with self._lock:
            return list(self.revolutions)

    def sent_revolutions(self) -> list[SentRevolution]:
        """Every revolution sent so far, the one being sent included (its points so far)."""
        with self._lock:
            pending = getattr(self, "_pending_rev", None)
            return list(self.revolutions) + ([pending] if pending is not None and pending.angles_deg else [])

    def scan_bytes(self, count: int, mode: str = "standard") -> bytes:
        """The next ``count`` nodes (``standard``) or capsules (``express``) of a scan, without a pty or pacing.

        They go through the fault injector (the ``faults`` schedule at ``clock``'s time) and are
        recorded in :attr:`revolutions` exactly as when streaming; for tests and measurements that
        feed a decoder directly.
        """
        if mode not in ("standard", "express"):
            raise ValueError(f"mode must be 'standard' or 'express', got {mode!r}")
        with self._lock:
            if not hasattr(self, "_decoder"):
                self.on_plug()
            if self.mode != mode:
                self._begin_scan(mode)
            out = bytearray()
            for _ in range(count):
                self._apply_schedule()
                start = len(self._out)
                if mode == "standard":
                    self._send_node()
                else:
                    self._send_capsule()
                self._sent += 1
                out += self._out[start:]
                del self._out[start:]
        return bytes(out)

    # ------------------------------------------------------------------ requests

    def on_bytes(self, data: bytes) -> None:
        for request in self._decoder.feed(data):
            self.requests.append(request)
            self._handle(request)

    def _reply(self, descriptor: p.Descriptor, payload: bytes) -> None:
        self.emit(descriptor.encode())
        self.emit_frame(payload, checksum_at=None)

    def _handle(self, req: p.Request) -> None:
        cmd = req.cmd
        if cmd == p.CMD_STOP:
            self._end_scan()
            return
        if cmd == p.CMD_RESET:
            self.resets += 1
            self._end_scan()
            if self.reset_clears_error and self.health.status == p.STATUS_ERROR:
                self.health = p.Health(p.STATUS_OK, 0)
            self.emit(BOOT_TEXT)
            return
        if cmd == p.CMD_SET_MOTOR_PWM:
            if self.pwm_supported and len(req.payload) == 2:
                self.motor_pwm = min(p.MAX_MOTOR_PWM, struct.unpack("<H", req.payload)[0])
                self.pwm_history.append(self.motor_pwm)
            return
        if self.scanning:
            return  # the unit ignores other requests while it scans
        if cmd == p.CMD_GET_INFO:
            self._reply(p.DESCRIPTOR_INFO, self.info.encode())
        elif cmd == p.CMD_GET_HEALTH:
            self._reply(p.DESCRIPTOR_HEALTH, self.health.encode())
        elif cmd == p.CMD_GET_SAMPLERATE:
            self._reply(p.DESCRIPTOR_SAMPLE_RATE, struct.pack("<HH", 500, 250))
        elif cmd == p.CMD_GET_ACC_BOARD_FLAG:
            if self.pwm_supported:
                self._reply(p.DESCRIPTOR_ACC_BOARD_FLAG, struct.pack("<I", 1))
        elif cmd in (p.CMD_SCAN, p.CMD_FORCE_SCAN):
            if self.health.status == p.STATUS_ERROR:
                return
            self.emit(p.DESCRIPTOR_SCAN.encode())
            self._begin_scan("standard")
        elif cmd == p.CMD_EXPRESS_SCAN:
            if self.health.status == p.STATUS_ERROR or req.payload[:1] != b"\x00":
                return
            self.emit(p.DESCRIPTOR_EXPRESS.encode())
            self._begin_scan("express")
        # anything else (GET_LIDAR_CONF, HQ modes...) is not answered, as by old firmware

    def _begin_scan(self, mode: str) -> None:
        self.mode = mode
        self._t0 = -1.0
        self._sent = 0
        self._capsule_plan = []
        self._pending_rev = None

    def _end_scan(self) -> None:
        self.mode = None
        self._pending_rev = None

    # ------------------------------------------------------------------ streaming

    def on_tick(self, now: float) -> None:
        if not self.scanning or not self.motor_running:
            if self.scanning:
                self._t0 = -1.0
            return
        if self._t0 < 0:
            self._t0 = now - self._sent / self._rate()
        due = int((now - self._t0) * self._rate())
        budget = max(1, int(self._rate() * 0.05))  # never more than 50 ms worth in one tick
        count = min(due - self._sent, budget)
        for _ in range(max(0, count)):
            if self.mode == "standard":
                self._send_node()
            else:
                self._send_capsule()
            self._sent += 1

    def _rate(self) -> float:
        per_rev = self.samples_per_rev if self.mode == "standard" else self.capsules_per_rev
        return per_rev * self.rev_hz * self.speedup

    def _distances(self, angles_deg: np.ndarray) -> np.ndarray:
        mm = self.scene(angles_deg)
        mm = mm + self.rng.normal(0.0, self.noise_mm, mm.shape) * (mm > 0)
        mm[self.rng.random(mm.shape) < self.dropout] = 0.0
        return np.clip(mm, 0.0, 16383.0)

    def _send_node(self) -> None:
        n = self.samples_per_rev
        i = self._sent % n
        if i == 0:
            self._rev_offset_q6 = int(self.rng.integers(0, 64))
            if self._pending_rev is not None and self._pending_rev.angles_deg:  # a turn a fault kept back is not recorded
                self.revolutions.append(self._pending_rev)
            self._pending_rev = SentRevolution()
            self._plan_nodes()
        angle_q6, dist_q2, quality = self._node_plan[0][i], self._node_plan[1][i], self._node_plan[2][i]
        self.emit_frame(p.encode_node(i == 0, quality, angle_q6, dist_q2))
        rev = self._pending_rev
        if rev is not None and self.sending:
            rev.angles_deg.append(angle_q6 / 64.0)
            rev.distances_mm.append(dist_q2 / 4.0)
            rev.qualities.append(quality)

    def _plan_nodes(self) -> None:
        """Angles, distances and qualities of the whole revolution about to be sent (one numpy pass)."""
        n = self.samples_per_rev
        angle_q6 = (np.rint(np.arange(n) * (360 * 64) / n).astype(np.int64) + self._rev_offset_q6) % (360 * 64)
        dist_q2 = np.minimum(np.rint(self._distances(angle_q6 / 64.0) * 4), 0xFFFF).astype(np.int64)
        quality = np.where(dist_q2 > 0, self.rng.integers(10, 48, n), 0)
        self._node_plan = (angle_q6.tolist(), dist_q2.tolist(), quality.tolist())

    def _plan_capsule(self, index: int) -> tuple[int, list[int]]:
        """Start angle of capsule ``index`` of this scan; distances are planned when the next start is known."""
        c = index % self.capsules_per_rev
        if c == 0:
            self._rev_offset_q6 = int(self.rng.integers(0, 64))
        start_q6 = (round(c * 360 * 64 / self.capsules_per_rev) + self._rev_offset_q6) % (360 * 64)
        return start_q6, []

    def _send_capsule(self) -> None:
        index = self._sent
        if not self._capsule_plan:
            self._capsule_plan.append(self._plan_capsule(index))
        self._capsule_plan.append(self._plan_capsule(index + 1))
        (start_q6, _), (next_q6, _) = self._capsule_plan[0], self._capsule_plan[1]
        diff = (next_q6 - start_q6) % (360 * 64)
        angles = (start_q6 / 64.0 + diff / 64.0 / p.CAPSULE_SAMPLES * np.arange(p.CAPSULE_SAMPLES)) % 360.0
        distances = [round(float(d)) for d in self._distances(angles)]
        self.emit_frame(p.encode_capsule(start_q6, distances, start=index == 0), checksum_at=0)
        self._capsule_plan.pop(0)
        # record the samples a decoder gets for this capsule (needs the next start, which is now fixed)
        capsule = p.Capsule(index == 0, start_q6, tuple(distances), (0,) * p.CAPSULE_SAMPLES)
        points = p.capsule_measurements(capsule, next_q6, first=index == 0)
        if index % self.capsules_per_rev == 0:
            if self._pending_rev is not None and self._pending_rev.angles_deg:
                self.revolutions.append(self._pending_rev)
            self._pending_rev = SentRevolution()
        rev = self._pending_rev
        if rev is not None and self.sending:
            for m in points:
                rev.angles_deg.append(m.angle_deg)
                rev.distances_mm.append(m.distance_mm)
                rev.qualities.append(m.quality)


def ideal_points(rev: SentRevolution) -> tuple[np.ndarray, np.ndarray]:
    """(angles_deg, ranges_m) of the valid points of a sent revolution."""
    a = np.array(rev.angles_deg)
    d = np.array(rev.distances_mm)
    keep = d > 0
    return a[keep], d[keep] / 1000.0


@dataclass(frozen=True, slots=True)
class ScanCoverage:
    """How one decoded scan compares with what the fake sent (valid points only, matched exactly)."""

    points: int
    #: the largest share of one sent revolution's valid points that the scan holds
    best_fraction: float
    #: index (in the sent list) of that revolution, -1 when the scan matches none
    best_revolution: int
    #: points of the scan that match no point of any sent revolution
    never_sent: int

    @property
    def never_sent_fraction(self) -> float:
        return self.never_sent / self.points if self.points else 0.0


def _point_keys(angles_deg: Sequence[float], ranges_m: Sequence[float]) -> list[tuple[int, int]]:
    """Protocol units (q6 degrees, q2 millimetres), in which sent and decoded points compare exactly."""
    return [(round(a * 64.0), round(r * 4000.0)) for a, r in zip(angles_deg, ranges_m, strict=True)]


def scan_coverage(scans: Iterable[Mapping[str, Sequence[float]]], sent: Sequence[SentRevolution]) -> list[ScanCoverage]:
    """Compare decoded scans (``{"angles_deg", "ranges_m"}``, as ``probe lidar --scans`` prints them)
    with the revolutions the fake sent: per scan, the best share of one revolution it holds and how
    many of its points were never sent."""
    owners: dict[tuple[int, int], list[int]] = {}
    sizes: list[int] = []
    for k, rev in enumerate(sent):
        angles, ranges = ideal_points(rev)
        keys = set(_point_keys(list(angles), list(ranges)))
        sizes.append(len(keys))
        for key in keys:
            owners.setdefault(key, []).append(k)
    out: list[ScanCoverage] = []
    for scan in scans:
        points = _point_keys(scan["angles_deg"], scan["ranges_m"])
        hits = Counter(k for key in set(points) for k in owners.get(key, ()))
        never = sum(1 for key in points if key not in owners)
        if hits:
            best, count = max(hits.items(), key=lambda kv: (kv[1] / max(sizes[kv[0]], 1), -kv[0]))
            fraction = count / max(sizes[best], 1)
        else:
            best, fraction = -1, 0.0
        out.append(ScanCoverage(len(points), fraction, best, never))
    return out


def read_sent_record(path: str | Path) -> list[SentRevolution]:
    """Revolutions from a ``probe fake lidar --record`` file (one JSON object per line; a last line
    without its newline is one still being written, and is left out)."""
    out: list[SentRevolution] = []
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read the sent-revolution record: {exc.strerror}", source=str(path)) from None
    lines = text.split("\n")[:-1]
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
            out.append(SentRevolution([float(a) for a in obj["angles_deg"]], [float(d) for d in obj["distances_mm"]],
                                      [int(q) for q in obj["qualities"]]))
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"not a sent-revolution record: {exc}", source=f"{path}:{number}") from None
    return out


def write_sent_record(path: str | Path, revolutions: Iterable[SentRevolution], *, append: bool = False) -> None:
    """Write (or append) revolutions as ``read_sent_record`` reads them."""
    with Path(path).open("a" if append else "w") as fh:
        for rev in revolutions:
            fh.write(json.dumps({"angles_deg": rev.angles_deg, "distances_mm": rev.distances_mm,
                                 "qualities": rev.qualities}) + "\n")


__all__ = ["BOOT_TEXT", "FakeRplidar", "ScanCoverage", "SentRevolution", "corridor_scene", "ideal_points",
           "read_sent_record", "scan_coverage", "write_sent_record"]


def _plugin() -> type:
    from pydantic import Field
    from trenchbot.plugins.sensors.rplidar.driver import RplidarDevice

    class RplidarFakePty(DriverWithOwnFake, RplidarDevice):
        """The rplidar driver against a fake RPLIDAR A2 on its own pty: every byte of the real protocol, no hardware."""

        name = "rplidar-fake-pty"

        class Config(RplidarDevice.Config):
            port: str = Field("", description="ignored: set to the fake's pty at configure")
            motor_spinup_s: float = Field(0.0, ge=0)
            reset_settle_s: float = Field(0.05, ge=0)
            speedup: float = Field(1.0, gt=0, description="the fake streams this many times faster than 10 Hz")
            corridor_width: float = Field(1.0, gt=0, description="the fake's straight corridor, m")
            faults: Faults = Field(default_factory=list, description=FAULTS_DESCRIPTION)
            stray_rate: float = Field(0.0, ge=0, le=1, description="the fake inserts a random byte before a byte "
                                      "with this probability (line noise)")

        config: Config

        def start_fake(self) -> FakeRplidar:
            seed = int(self.context.rng(self.instance_id).integers(0, 2**31))
            return FakeRplidar(seed=seed, speedup=self.config.speedup, faults=self.config.faults,
                               stray_rate=self.config.stray_rate,
                               scene=corridor_scene(self.config.corridor_width)).start()

    return RplidarFakePty


RplidarFakePty = _plugin()
PLUGINS = [RplidarFakePty]
