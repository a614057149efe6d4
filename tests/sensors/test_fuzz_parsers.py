"""Fuzz every parser with random and mutated byte streams (hypothesis).

Properties, per parser: it never raises anything but the driver's typed error (stream decoders
never raise at all), it never hangs (each example has a deadline; request/response paths have
timeouts), and after garbage it resynchronises: the valid frames that follow decode exactly.
"""

from __future__ import annotations

import contextlib
import struct
import time
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from trenchbot.core.errors import DeviceError, DeviceTimeout, ProtocolError
from trenchbot.plugins.sensors.chassis import protocol as cp
from trenchbot.plugins.sensors.envboard import modbus_rtu as mb
from trenchbot.plugins.sensors.envboard import registers as reg
from trenchbot.plugins.sensors.mpu6050 import registers as mr
from trenchbot.plugins.sensors.mpu6050.driver import Mpu6050
from trenchbot.plugins.sensors.mpu6050.fake import FakeMpu6050Bus
from trenchbot.plugins.sensors.rplidar import protocol as p
from trenchbot.plugins.sensors.rplidar.client import RplidarClient

FUZZ = settings(max_examples=60, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
garbage = st.binary(min_size=0, max_size=300)
chunks = st.lists(st.integers(1, 64), min_size=1, max_size=40)


def feed_in_chunks(feed: Callable[[bytes], list], data: bytes, sizes: list[int]) -> list:
    out: list = []
    i = 0
    k = 0
    while i < len(data):
        n = sizes[k % len(sizes)]
        out += feed(data[i : i + n])
        i += n
        k += 1
    return out


def mutate(data: bytes, flips: list[tuple[int, int]]) -> bytes:
    out = bytearray(data)
    for pos, value in flips:
        if out:
            out[pos % len(out)] ^= value or 1
    return bytes(out)


flips = st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=8)


# --------------------------------------------------------------------------- RPLIDAR standard nodes


def realistic_nodes(seed: int, count: int) -> list[tuple[bool, int, int, int]]:
    """A revolution as the A2 sends it: angles rising by ~1.8 deg, varied distances and qualities."""
    rng = np.random.default_rng(seed)
    angle = float(rng.uniform(0, 2))
    out = []
    for k in range(count):
        angle = (angle + rng.uniform(1.2, 2.4)) % 360
        dist = 0 if rng.random() < 0.05 else int(rng.integers(600, 48000))
        out.append((k == 0, int(rng.integers(0, 64)) if dist else 0, round(angle * 64) % (360 * 64), dist))
    return out


@FUZZ
@given(data=garbage, sizes=chunks)
def test_node_decoder_never_raises_on_random_bytes(data: bytes, sizes: list[int]) -> None:
    decoder = p.NodeDecoder()
    out = feed_in_chunks(decoder.feed, data, sizes)
    assert len(out) <= len(data) // p.NODE_SIZE
    for m in out:
        assert 0 <= m.angle_deg < 512 and 0 <= m.distance_mm < 16384 and 0 <= m.quality < 64


@FUZZ
@given(prefix=garbage, seed=st.integers(0, 2**16), sizes=chunks, flip=flips)
def test_node_decoder_resynchronises_after_garbage_and_corruption(
    prefix: bytes, seed: int, sizes: list[int], flip: list[tuple[int, int]]
) -> None:
    nodes = realistic_nodes(seed, 40)
    stream = b"".join(p.encode_node(*n) for n in nodes)
    corrupted = mutate(stream[:50], flip) + stream[50:]  # damage inside the first 10 nodes
    decoder = p.NodeDecoder()
    out = feed_in_chunks(decoder.feed, prefix + corrupted, sizes) + decoder.flush()
    tail = [(m.start, m.quality, round(m.angle_deg * 64), round(m.distance_mm * 4)) for m in out[-10:]]
    assert tail == nodes[-10:]


# --------------------------------------------------------------------------- RPLIDAR express capsules


def capsules(seed: int, count: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, 360 * 64))
    out = []
    for k in range(count):
        out.append(p.encode_capsule(start, [int(d) for d in rng.integers(0, 16384, 32)], start=k == 0))
        start = (start + int(rng.integers(900, 1100))) % (360 * 64)
    return out


@FUZZ
@given(data=garbage, sizes=chunks)
def test_capsule_decoder_never_raises_on_random_bytes(data: bytes, sizes: list[int]) -> None:
    decoder = p.CapsuleDecoder()
    out = feed_in_chunks(decoder.feed, data, sizes)
    assert len(out) <= 32 * (len(data) // p.CAPSULE_SIZE)


@FUZZ
@given(prefix=garbage, seed=st.integers(0, 2**16), sizes=chunks, flip=flips)
def test_capsule_decoder_resynchronises_after_garbage_and_bad_checksums(
    prefix: bytes, seed: int, sizes: list[int], flip: list[tuple[int, int]]
) -> None:
    caps = capsules(seed, 7)
    clean = p.CapsuleDecoder().feed(b"".join(caps[3:]))  # what capsules 3..6 give on their own
    damaged = mutate(caps[0] + caps[1], flip) + b"".join(caps[2:])
    out = feed_in_chunks(p.CapsuleDecoder().feed, prefix + damaged, sizes)
    assert len(clean) == 96 and out[-96:] == clean


@FUZZ
@given(data=garbage, sizes=chunks)
def test_lidar_request_decoder_never_raises(data: bytes, sizes: list[int]) -> None:
    decoder = p.RequestDecoder()
    feed_in_chunks(decoder.feed, data, sizes)
    assert decoder.feed(p.encode_request(p.CMD_STOP) * 0) == []


@FUZZ
@given(prefix=garbage, sizes=chunks)
def test_lidar_request_decoder_resynchronises(prefix: bytes, sizes: list[int]) -> None:
    tail = p.motor_pwm_request(0) + p.encode_request(p.CMD_GET_INFO) + p.express_scan_request(0)
    # a payload command's size byte in the garbage may swallow up to 256 bytes: pad with STOPs first
    data = prefix + p.encode_request(p.CMD_STOP) * 130 + tail
    reqs = feed_in_chunks(p.RequestDecoder().feed, data, sizes)
    assert [r.cmd for r in reqs[-3:]] == [p.CMD_SET_MOTOR_PWM, p.CMD_GET_INFO, p.CMD_EXPRESS_SCAN]


# --------------------------------------------------------------------------- RPLIDAR single responses


class ScriptedLink:
    """A SerialLink stand-in: each write queues ``reply(request)``; read returns it in small pieces."""

    port = "scripted"

    def __init__(self, reply: Callable[[bytes], bytes]) -> None:
        self.reply = reply
        self.pending = bytearray()

    def write(self, data: bytes) -> None:
        self.pending += self.reply(data)

    def read(self, size: int = 4096) -> bytes:
        if not self.pending:
            time.sleep(0.001)
            return b""
        n = min(size, 7)
        data = bytes(self.pending[:n])
        del self.pending[:n]
        return data

    def flush_input(self, settle_s: float = 0.0) -> int:
        n = len(self.pending)
        self.pending.clear()
        return n

    def set_dtr(self, asserted: bool) -> bool:
        return False


INFO_REPLY = p.DESCRIPTOR_INFO.encode() + p.DeviceInfo(0x28, 1, 29, 2, bytes(16)).encode()


@FUZZ
@given(noise=garbage)
def test_get_info_raises_only_typed_errors_on_random_replies(noise: bytes) -> None:
    client = RplidarClient(ScriptedLink(lambda req: noise), timeout=0.05)  # type: ignore[arg-type]
    with contextlib.suppress(DeviceTimeout, ProtocolError):
        client.get_info()


@FUZZ
@given(noise=garbage.filter(lambda b: b"\xa5\x5a" not in b and not b.endswith(b"\xa5")))
def test_get_info_finds_the_descriptor_after_stale_bytes(noise: bytes) -> None:
    client = RplidarClient(ScriptedLink(lambda req: noise + INFO_REPLY), timeout=0.5)  # type: ignore[arg-type]
    assert client.get_info().firmware == "1.29"


# --------------------------------------------------------------------------- chassis protocol


@FUZZ
@given(data=garbage, sizes=chunks)
def test_chassis_decoder_never_raises(data: bytes, sizes: list[int]) -> None:
    frames = feed_in_chunks(cp.FrameDecoder().feed, data, sizes)
    for frame in frames:  # whatever passed the CRC, the typed decoders only raise ProtocolError
        for decode in (cp.decode_status, cp.decode_info, cp.decode_set_speed, cp.decode_nack):
            with contextlib.suppress(ProtocolError):
                decode(frame)


@FUZZ
@given(prefix=garbage, sizes=chunks, flip=flips, ticks=st.integers(-(2**31), 2**31 - 1))
def test_chassis_decoder_resynchronises(prefix: bytes, sizes: list[int], flip: list[tuple[int, int]], ticks: int) -> None:
    statuses = [cp.Status(1000 + k, ticks, -ticks // 2, 100, -100, k % 16, 24000) for k in range(6)]
    frames = [s.encode() for s in statuses]
    damaged = mutate(frames[0], flip) + b"".join(frames[1:])
    # a length byte in the garbage may swallow up to 70 bytes of what follows
    out = feed_in_chunks(cp.FrameDecoder().feed, prefix + cp.stop() * 12 + damaged, sizes)
    decoded = [cp.decode_status(f) for f in out if f.kind == cp.STATUS]
    assert decoded[-5:] == statuses[-5:]


# --------------------------------------------------------------------------- Modbus RTU (env board)


@FUZZ
@given(data=garbage, sizes=chunks)
def test_modbus_request_decoder_never_raises(data: bytes, sizes: list[int]) -> None:
    feed_in_chunks(mb.RequestDecoder().feed, data, sizes)


@FUZZ
@given(prefix=garbage, sizes=chunks)
def test_modbus_request_decoder_resynchronises(prefix: bytes, sizes: list[int]) -> None:
    requests = [mb.encode_read(1, mb.READ_INPUT, 0, 9), mb.encode_write_single(1, 0x102, 8),
                mb.encode_read(1, mb.READ_HOLDING, 0x100, 5)]
    decoder = mb.RequestDecoder()
    out = feed_in_chunks(decoder.feed, prefix, sizes)
    decoder.clear()  # the slave's t3.5 silence between the noise and the next request
    out = feed_in_chunks(decoder.feed, b"".join(requests), sizes)
    assert [(r.function, r.address, r.value) for r in out] == [(4, 0, 9), (6, 0x102, 8), (3, 0x100, 5)]


class ScriptedSerial:
    """Stands in for minimalmodbus's pyserial port: answers each request with ``reply(request)``."""

    def __init__(self, reply: Callable[[bytes], bytes]) -> None:
        self.reply = reply
        self.pending = b""
        self.timeout = 0.05
        self.baudrate = 9600
        self.port = "scripted"
        self.is_open = True

    def write(self, data: bytes) -> int:
        self.pending = self.reply(bytes(data))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        data, self.pending = self.pending[:size], self.pending[size:]
        return data

    def reset_input_buffer(self) -> None:
        self.pending = b""

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    @property
    def in_waiting(self) -> int:
        return len(self.pending)


def env_client(reply: Callable[[bytes], bytes]):
    pytest.importorskip("minimalmodbus")
    from trenchbot.plugins.sensors.envboard.driver import EnvBoardClient

    return EnvBoardClient(ScriptedSerial(reply), 1, timeout=0.05)


GOOD_INPUTS = reg.encode_inputs(reg.EnvReading(1.0, 2.0, 0.5, 20.9, 18.25, 80.0, 12.0, 0, 7))


def good_reply(request: bytes) -> bytes:
    return mb.encode_read_response(1, mb.READ_INPUT, GOOD_INPUTS)


@FUZZ
@given(noise=garbage, flip=flips)
def test_env_driver_raises_only_typed_errors_then_recovers(noise: bytes, flip: list[tuple[int, int]]) -> None:
    replies = [noise, mutate(good_reply(b""), flip), b""]
    calls = iter([*replies, good_reply(b"")])
    client = env_client(lambda req: next(calls))
    for _ in replies:
        with contextlib.suppress(DeviceTimeout, ProtocolError):
            client.read_inputs()
    assert client.read_inputs().sequence == 7  # the next valid answer decodes


# --------------------------------------------------------------------------- MPU6050 over a noisy bus


class NoisyBus(FakeMpu6050Bus):
    """The fake chip behind a bus that returns random bytes, short blocks and I/O errors."""

    def __init__(self, seed: int, script: list[int]) -> None:
        super().__init__(seed=seed)
        self.script = script
        self.k = 0

    def _mode(self) -> int:
        self.k += 1
        return self.script[self.k % len(self.script)] if self.script else 0

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        mode = self._mode()
        if mode == 1:
            raise OSError(121, "Remote I/O error")
        if mode == 2:
            return int(self.rng.integers(0, 256))
        return super().read_byte_data(i2c_addr, register)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: bool | None = None) -> list[int]:
        mode = self._mode()
        if mode == 1:
            raise OSError(121, "Remote I/O error")
        if mode == 2:
            return [int(v) for v in self.rng.integers(0, 256, length)]
        if mode == 3:
            return super().read_i2c_block_data(i2c_addr, register, length)[: max(0, length - 3)]
        return super().read_i2c_block_data(i2c_addr, register, length)


@FUZZ
@given(seed=st.integers(0, 1000), script=st.lists(st.integers(0, 3), max_size=12))
def test_mpu6050_raises_only_device_errors_on_a_noisy_bus(seed: int, script: list[int]) -> None:
    chip = Mpu6050(NoisyBus(seed, script))
    chip.write_reg(mr.PWR_MGMT_1, mr.CLKSEL_PLL_XGYRO)
    chip.write_reg(mr.USER_CTRL, mr.USER_FIFO_EN)
    chip.write_reg(mr.FIFO_EN, mr.FIFO_EN_ACCEL_GYRO)
    for _ in range(6):
        try:
            chip.read_burst()
            chip.read_fifo()
        except DeviceError:
            pass
        chip.bus.regs[mr.FIFO_COUNTH : mr.FIFO_COUNTH + 2] = struct.pack(">H", seed * 7 % 2048)  # type: ignore[attr-defined]


@FUZZ
@given(data=st.binary(min_size=0, max_size=40))
def test_mpu6050_sample_decoders_raise_only_protocol_errors(data: bytes) -> None:
    for decode in (mr.decode_burst, mr.decode_fifo_sample):
        with contextlib.suppress(ProtocolError):
            decode(data)
    with contextlib.suppress(ProtocolError):
        reg.decode_inputs(list(struct.unpack(f">{len(data) // 2}H", data[: len(data) // 2 * 2])))
