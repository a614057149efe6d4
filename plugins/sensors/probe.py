"""``trenchbot probe lidar|imu|chassis|env|depth``: talk to one device directly, the first thing to run when wiring.

Each command opens one device with the same code the drivers use, prints what it says, and exits
non-zero with a one-line reason when it does not answer (a :class:`~trenchbot.core.errors.DeviceError`).
``probe fake lidar|chassis|env`` serves a simulated device on a pseudo-terminal, to try the probes
and profiles without hardware.
"""

from __future__ import annotations

import math
import signal
import time
from typing import Annotated, Any

import numpy as np
import typer
from trenchbot.core import jsonout
from trenchbot.core.cli import subgroup
from trenchbot.core.errors import ConfigError, DeviceError, DeviceTimeout

JsonOption = Annotated[bool, typer.Option("--json", help="Machine-readable JSON on stdout.")]


def _emit(obj: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(jsonout.dumps(obj))
    else:
        for key, value in obj.items():
            typer.echo(f"{key}: {value}")


def _int(text: str, what: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise ConfigError(f"{what} must be an integer (decimal or 0x..), got {text!r}") from None


def probe_lidar(
    port: str,
    baud: int = 115200,
    mode: str = "standard",
    info: bool = False,
    scans: int = 0,
    as_json: bool = False,
    timeout: float = 3.0,
    pwm: int = 660,
    spinup: float = 0.5,
    against: str | None = None,
) -> None:
    from trenchbot.plugins.sensors.rplidar import protocol as p
    from trenchbot.plugins.sensors.rplidar.client import RplidarClient
    from trenchbot.plugins.sensors.rplidar.revolution import RevolutionAssembler
    from trenchbot.plugins.sensors.serial_link import SerialLink

    if mode not in ("standard", "express"):
        raise ConfigError(f"--mode must be standard or express, got {mode!r}")
    if scans < 0:
        raise ConfigError("--scans must be >= 0")
    link = SerialLink(port, baud, timeout=0.05, what="RPLIDAR")
    client = RplidarClient(link, timeout=timeout, reset_settle_s=0.5)
    try:
        client.stop()
        device = client.get_info()
        health = client.ensure_healthy()
        if info or not scans:
            report = {**device.as_json(), "health": health.as_json(), "port": port, "baudrate": baud}
            if info:
                typer.echo(jsonout.dumps(report))
            else:
                _emit(report, as_json)
        if not scans:
            return
        if health.status == p.STATUS_ERROR:
            raise DeviceError(f"RPLIDAR on {port!r}: health is 'error' (code 0x{health.error_code:04X}) after RESET")
        pwm_ok = client.supports_pwm()
        if pwm_ok:
            client.set_motor_pwm(pwm)
        client.set_motor_dtr(True)
        if spinup:
            time.sleep(spinup)
        client.start_scan(mode)
        assembler = RevolutionAssembler("start" if mode == "standard" else "wrap")
        printed = 0
        last = time.monotonic()
        got: list[dict[str, Any]] = []
        while printed < scans:
            for rev in assembler.feed(client.read_measurements(), time.monotonic()):
                if against is None:
                    typer.echo(jsonout.dumps(rev.as_json()))
                else:
                    got.append(rev.as_json())
                printed += 1
                last = time.monotonic()
                if printed >= scans:
                    break
            if time.monotonic() - last > timeout:
                raise DeviceTimeout(
                    f"RPLIDAR on {port!r}: no complete revolution within {timeout:.1f} s "
                    f"({printed} of {scans} printed; motor spinning?)"
                )
    finally:
        try:
            client.stop()
            client.set_motor_pwm(0)
            client.set_motor_dtr(False)
        except DeviceError:
            pass
        link.close()
    if against is not None:
        print_coverage(got, against)


def print_coverage(scans: list[dict[str, Any]], record: str, settle_s: float = 0.5) -> None:
    """One line per scan: how much of one sent revolution it holds and how many of its points were never
    sent, against a ``probe fake lidar --record`` file; then a summary line."""
    from trenchbot.plugins.sensors.rplidar.fake import read_sent_record, scan_coverage

    time.sleep(settle_s)  # the fake appends the revolutions it finished every 0.1 s
    coverage = scan_coverage(scans, read_sent_record(record))
    for k, c in enumerate(coverage):
        typer.echo(jsonout.dumps({"scan": k, "points": c.points, "held": round(c.best_fraction, 4),
                                  "never_sent": c.never_sent, "never_sent_fraction": round(c.never_sent_fraction, 4)}))
    if coverage:
        points = sum(c.points for c in coverage)
        typer.echo(jsonout.dumps({
            "scans": len(coverage), "held_min": round(min(c.best_fraction for c in coverage), 4),
            "held_mean": round(sum(c.best_fraction for c in coverage) / len(coverage), 4),
            "never_sent_fraction": round(sum(c.never_sent for c in coverage) / max(points, 1), 4)}))


def probe_imu(bus: str, address: str, samples: int, fifo: bool, calibrate: int, as_json: bool,
              fake: bool = False) -> None:
    from trenchbot.plugins.sensors.mpu6050 import registers as r
    from trenchbot.plugins.sensors.mpu6050.driver import Mpu6050, open_smbus
    from trenchbot.plugins.sensors.mpu6050.fake import FakeMpu6050Bus

    addr = _int(address, "--address")
    bus_ref: int | str = int(bus) if bus.isdigit() else bus
    where = "fake I2C bus" if fake else (f"/dev/i2c-{bus_ref}" if isinstance(bus_ref, int) else bus_ref)
    handle = FakeMpu6050Bus() if fake else open_smbus(bus_ref)
    try:
        chip = Mpu6050(handle, addr, where=where)
        try:
            who = chip.who_am_i()
        except DeviceError:
            raise DeviceError(f"no MPU6050 answers at address 0x{addr:02X} on {where}") from None
        note = "genuine" if who == r.WHO_AM_I_GENUINE else ("known clone" if who in r.WHO_AM_I_CLONES else "unexpected")
        chip.setup(fifo=fifo)
        bias = chip.calibrate(calibrate) if calibrate else None
        _emit(
            {"bus": where, "address": f"0x{addr:02X}", "who_am_i": f"0x{who:02X}", "who_am_i_note": note,
             "rate_hz": chip.rate_hz, "gyro_bias_rad_s": None if bias is None else [float(b) for b in bias]},
            as_json,
        )
        printed = 0
        t0 = time.monotonic()
        while printed < samples:
            raws = chip.read_fifo() if fifo else [chip.read_burst()]
            for raw in raws[: samples - printed]:
                a, g, temp = chip.scale(raw)
                line = {"t": round(time.monotonic() - t0, 4), "accel_m_s2": a, "gyro_rad_s": g, "temperature_c": temp}
                typer.echo(jsonout.dumps(line) if as_json else
                           f"accel {a[0]:+8.3f} {a[1]:+8.3f} {a[2]:+8.3f} m/s2   gyro {g[0]:+7.4f} {g[1]:+7.4f} "
                           f"{g[2]:+7.4f} rad/s   {'' if temp is None else f'{temp:.1f} C'}")
                printed += 1
            time.sleep(0.02 if fifo else 1.0 / chip.rate_hz)
    finally:
        handle.close()


def probe_chassis(port: str, baud: int, samples: int, drive: tuple[float, float] | None, seconds: float,
                  as_json: bool) -> None:
    from trenchbot.plugins.sensors.chassis import protocol as p
    from trenchbot.plugins.sensors.chassis.driver import ChassisClient
    from trenchbot.plugins.sensors.serial_link import SerialLink

    link = SerialLink(port, baud, timeout=0.02, what="chassis controller")
    client = ChassisClient(link, timeout=1.0)
    try:
        client.send(p.stop())
        link.flush_input(0.01)
        info = client.request_info()
        _emit({"port": port, **info.as_json()}, as_json)
        client.send(p.set_stream(20))
        printed = 0
        t0 = time.monotonic()
        deadline = t0 + (seconds if drive else 0.0)
        last = t0
        while printed < samples or time.monotonic() < deadline:
            if drive and time.monotonic() < deadline:
                client.send(p.set_speed(round(drive[0] * 1000), round(drive[1] * 1000)))
            for frame in client.frames():
                if frame.kind == p.STATUS and printed < samples:
                    status = p.decode_status(frame)
                    typer.echo(jsonout.dumps(status.as_json()) if as_json else
                               f"ticks L {status.left_ticks:>9} R {status.right_ticks:>9}   speed L {status.left_mm_s:>5} "
                               f"R {status.right_mm_s:>5} mm/s   flags 0x{status.flags:02X}   {status.battery_mv / 1000:.2f} V")
                    printed += 1
                    last = time.monotonic()
            if time.monotonic() - last > 1.0:
                raise DeviceTimeout(f"chassis controller on {port!r} sends no STATUS frames")
            time.sleep(0.05)
    finally:
        try:
            client.send(p.stop())
            client.send(p.set_stream(0))
        except DeviceError:
            pass
        link.close()


def probe_env(port: str, baud: int, slave: int, samples: int, as_json: bool) -> None:
    from trenchbot.plugins.sensors.envboard.driver import EnvBoardClient

    client = EnvBoardClient(port, slave, baudrate=baud)
    try:
        try:
            identity = client.read_identity()
        except DeviceTimeout:
            raise DeviceTimeout(f"no Modbus slave {slave} answers on {port!r} at {baud} baud") from None
        _emit({"port": port, "slave": slave, **identity, "device_id": f"0x{identity['device_id']:04X}"}, as_json)
        for k in range(samples):
            reading = client.read_inputs()
            _emit(reading.as_json(), as_json)
            if k + 1 < samples:
                time.sleep(0.5)
    finally:
        client.close()


def probe_depth(redist: str | None, frames: int, fake: bool, as_json: bool) -> None:
    from trenchbot.core.context import RuntimeContext
    from trenchbot.plugins.sensors.astra import AstraDepth

    device = AstraDepth({"redist": redist, "backend": "fake" if fake else "openni"}, context=RuntimeContext())
    try:
        device.configure()
        assert device.backend is not None
        k = device.intrinsics
        _emit({"backend": device.config.backend, "width": k.width, "height": k.height, "fx": round(k.fx, 2),
               "fy": round(k.fy, 2)}, as_json)
        for _ in range(frames):
            raw = device.backend.read(2.0)
            if raw is None:
                raise DeviceTimeout("astra-depth: no depth frame within 2 s")
            valid = raw > 0
            stats = {
                "valid_fraction": round(float(valid.mean()), 4),
                "min_m": float(raw[valid].min()) / 1000.0 if valid.any() else math.nan,
                "median_m": float(np.median(raw[valid])) / 1000.0 if valid.any() else math.nan,
                "max_m": float(raw[valid].max()) / 1000.0 if valid.any() else math.nan,
            }
            _emit(stats, as_json)
    finally:
        device.close()


def parse_fault_option(text: str) -> dict[str, Any]:
    """``KIND:AT_S:FOR_S[:RATE]`` (``--fault garbage:2:1:0.3``) -> a fault spec mapping."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise ConfigError(f"--fault must be KIND:AT_S:FOR_S[:RATE], got {text!r}")
    spec: dict[str, Any] = {"kind": parts[0]}
    for key, value in zip(("at_s", "for_s", "rate"), parts[1:], strict=False):
        try:
            spec[key] = float(value)
        except ValueError:
            raise ConfigError(f"--fault {text!r}: {key} must be a number, got {value!r}") from None
    return spec


def serve_fake(kind: str, link: str | None, seconds: float, speedup: float, *, seed: int = 0,
               faults: list[str] | None = None, stray_rate: float = 0.0, corrupt_rate: float = 0.0,
               record: str | None = None) -> None:
    """Serve one fake until ``seconds`` pass (0 = forever), Ctrl-C, SIGTERM or SIGHUP; its link goes with it."""
    from trenchbot.core.faults import parse_faults
    from trenchbot.plugins.sensors.chassis.fake import FakeChassis
    from trenchbot.plugins.sensors.envboard.fake import FakeEnvBoard
    from trenchbot.plugins.sensors.pty_fake import PtyFake
    from trenchbot.plugins.sensors.rplidar.fake import FakeRplidar, write_sent_record

    fakes: dict[str, type[PtyFake]] = {"lidar": FakeRplidar, "chassis": FakeChassis, "env": FakeEnvBoard}
    if kind not in fakes:
        raise ConfigError(f"fake device must be one of {', '.join(fakes)}, got {kind!r}")
    if not 0 <= stray_rate <= 1 or not 0 <= corrupt_rate <= 1:
        raise ConfigError("--stray-rate and --corrupt-rate must be within 0..1")
    if record is not None and kind != "lidar":
        raise ConfigError("--record is for the lidar fake (the revolutions it sent)")
    specs = parse_faults([parse_fault_option(text) for text in faults or []], where="--fault")
    fake: PtyFake
    if kind == "lidar":
        fake = FakeRplidar(link=link, speedup=speedup, seed=seed, faults=specs, stray_rate=stray_rate)
    else:
        fake = fakes[kind](link=link, seed=seed, faults=specs)
    fake.faults.corrupt_rate = corrupt_rate

    def terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt  # unwinds to the finally below, which removes the link

    # SIGINT too: a fake started in the background by a non-interactive shell inherits SIGINT ignored
    previous = {sig: signal.signal(sig, terminate) for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)}
    written = 0
    try:
        fake.start()
        typer.echo(jsonout.dumps({"device": kind, "port": fake.port}), err=False)
        end = time.monotonic() + seconds if seconds > 0 else math.inf
        while time.monotonic() < end:
            time.sleep(0.1)
            if record is not None and isinstance(fake, FakeRplidar):
                done = fake.complete_revolutions()
                if len(done) > written:  # appended as they complete, so a reader can compare at any time
                    write_sent_record(record, done[written:], append=written > 0)
                    written = len(done)
    except KeyboardInterrupt:
        pass
    finally:
        fake.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def register_commands(app: typer.Typer) -> None:
    probe = subgroup(app, "probe", "Talk to one device directly (lidar, imu, chassis, env, depth) when wiring the robot.")

    @probe.command("lidar")
    def lidar_cmd(
        port: Annotated[str, typer.Option("--port", "-p", help="Serial port, e.g. /dev/ttyUSB0.")],
        baud: Annotated[int, typer.Option("--baud", help="115200 (A2M8) or 256000 (A2M12).")] = 115200,
        mode: Annotated[str, typer.Option("--mode", help="standard (SCAN) or express (legacy capsules).")] = "standard",
        info: Annotated[bool, typer.Option("--info", help="One JSON object: model, firmware, hardware, serial, health.")] = False,
        scans: Annotated[int, typer.Option("--scans", help="Print N revolutions as JSON lines.")] = 0,
        as_json: JsonOption = False,
        timeout: Annotated[float, typer.Option("--timeout", help="Seconds to wait for an answer or a revolution.")] = 3.0,
        pwm: Annotated[int, typer.Option("--pwm", help="Motor PWM 1..1023.")] = 660,
        spinup: Annotated[float, typer.Option("--spinup", help="Seconds to let the motor spin up.")] = 0.5,
        against: Annotated[str | None, typer.Option(
            "--against", help="With --scans: instead of the points, print per scan how much of one revolution "
            "it holds, against a 'probe fake lidar --record' file.")] = None,
    ) -> None:
        """RPLIDAR A2: device info and health, or N revolutions in the device's own clockwise degrees.

        Each --scans line is {"angles_deg": [...], "ranges_m": [...], "qualities": [...]}, invalid
        (zero-distance) points left out.
        """
        probe_lidar(port, baud, mode, info, scans, as_json, timeout, pwm, spinup, against)

    @probe.command("imu")
    def imu_cmd(
        bus: Annotated[str, typer.Option("--bus", help="I2C bus number or /dev/i2c-N path.")] = "1",
        address: Annotated[str, typer.Option("--address", help="0x68 (AD0 low) or 0x69.")] = "0x68",
        samples: Annotated[int, typer.Option("--samples", help="Samples to print.")] = 10,
        fifo: Annotated[bool, typer.Option("--fifo/--burst", help="Read the FIFO or burst-read the registers.")] = False,
        calibrate: Annotated[int, typer.Option("--calibrate", help="Samples at rest for the gyro bias (0 = none).")] = 0,
        fake: Annotated[bool, typer.Option("--fake", help="A register-level fake chip instead of the bus.")] = False,
        as_json: JsonOption = False,
    ) -> None:
        """MPU6050: WHO_AM_I (clone values are reported, not refused), set-up for 200 Hz, samples."""
        probe_imu(bus, address, samples, fifo, calibrate, as_json, fake)

    @probe.command("chassis")
    def chassis_cmd(
        port: Annotated[str, typer.Option("--port", "-p", help="Serial port of the chassis controller.")],
        baud: Annotated[int, typer.Option("--baud")] = 115200,
        samples: Annotated[int, typer.Option("--samples", help="STATUS frames to print.")] = 5,
        drive: Annotated[tuple[float, float] | None, typer.Option("--drive", help="Left and right track m/s.")] = None,
        seconds: Annotated[float, typer.Option("--for", help="How long to drive (s).")] = 1.0,
        as_json: JsonOption = False,
    ) -> None:
        """Chassis controller: INFO (ticks per metre, watchdog, limits) and STATUS frames; --drive L R --for S."""
        probe_chassis(port, baud, samples, drive, seconds, as_json)

    @probe.command("env")
    def env_cmd(
        port: Annotated[str, typer.Option("--port", "-p", help="RS-485 adapter port.")],
        baud: Annotated[int, typer.Option("--baud")] = 9600,
        slave: Annotated[int, typer.Option("--slave", help="Modbus slave address.")] = 1,
        samples: Annotated[int, typer.Option("--samples", help="Readings to print.")] = 1,
        as_json: JsonOption = False,
    ) -> None:
        """Environmental board over Modbus RTU: identity, then gas / temperature / humidity / water readings."""
        probe_env(port, baud, slave, samples, as_json)

    @probe.command("depth")
    def depth_cmd(
        redist: Annotated[str | None, typer.Option("--redist", help="OpenNI2 Redist folder (libOpenNI2.so).")] = None,
        frames: Annotated[int, typer.Option("--frames", help="Frames to summarise.")] = 3,
        fake: Annotated[bool, typer.Option("--fake", help="Synthetic depth instead of OpenNI2.")] = False,
        as_json: JsonOption = False,
    ) -> None:
        """Astra Pro depth through OpenNI2: opens the stream and prints per-frame range statistics."""
        probe_depth(redist, frames, fake, as_json)

    @probe.command("fake")
    def fake_cmd(
        device: Annotated[str, typer.Argument(help="lidar, chassis or env.")],
        link: Annotated[str | None, typer.Option("--link", help="Also make this symlink to the pty.")] = None,
        seconds: Annotated[float, typer.Option("--seconds", help="Serve this long (0 = until Ctrl-C).")] = 0.0,
        speedup: Annotated[float, typer.Option("--speedup", help="Lidar: stream this many times faster.")] = 1.0,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the fake's noise and faults.")] = 0,
        fault: Annotated[list[str] | None, typer.Option(
            "--fault", help="KIND:AT_S:FOR_S[:RATE], kind silence|garbage|disconnect|freeze (repeatable).")] = None,
        stray_rate: Annotated[float, typer.Option(
            "--stray-rate", help="Insert a random byte before a byte with this probability (line noise).")] = 0.0,
        corrupt_rate: Annotated[float, typer.Option(
            "--corrupt-rate", help="Replace a byte with a random one with this probability.")] = 0.0,
        record: Annotated[str | None, typer.Option(
            "--record", help="Lidar: append every revolution sent to this file (JSON lines).")] = None,
    ) -> None:
        """Serve a simulated device on a pseudo-terminal; prints {"device", "port"} and serves until Ctrl-C.

        The --link symlink must not exist yet (an existing path is never replaced); it is removed on
        exit, Ctrl-C, SIGTERM and SIGHUP.
        """
        serve_fake(device, link, seconds, speedup, seed=seed, faults=fault, stray_rate=stray_rate,
                   corrupt_rate=corrupt_rate, record=record)
