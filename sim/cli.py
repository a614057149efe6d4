"""``trenchbot world generate|show|map`` and ``trenchbot sim record|snapshot``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from trenchbot.core import jsonout
from trenchbot.core.cli import subgroup
from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_write_text

#: ``world map --resolution`` bounds (m) and the most cells a map may have
MIN_MAP_RESOLUTION_M = 0.01
MAX_MAP_RESOLUTION_M = 1.0
MAX_MAP_CELLS = 50_000_000
#: the longest ``sim record`` (simulated seconds)
MAX_RECORD_S = 7200.0


def _parse_pose(text: str) -> tuple[float, float, float]:
    try:
        parts = [float(p) for p in text.split(",")]
    except ValueError:
        raise ConfigError(f"--at must be X,Y,YAW (m, m, deg), got {text!r}", key_path="at") from None
    if len(parts) == 2:
        parts.append(0.0)
    if len(parts) != 3:
        raise ConfigError(f"--at must be X,Y,YAW (m, m, deg), got {text!r}", key_path="at")
    if not all(math.isfinite(p) for p in parts):
        raise ConfigError(f"--at must be finite, got {text!r}", key_path="at")
    return parts[0], parts[1], parts[2]


def register_commands(app: typer.Typer) -> None:
    world_app = subgroup(app, "world", "Trench worlds: generate, draw, and export the ground-truth map.")
    sim_app = subgroup(app, "sim", "The trench simulator: record ROS 2 bags, snapshot what the sensors see.")

    @world_app.command("generate")
    def world_generate(
        out: Annotated[Path, typer.Option("--out", "-o", help="World YAML to write.")],
        seed: Annotated[int, typer.Option(help="Same seed -> same world.")] = 0,
        length: Annotated[float, typer.Option(help="Main trench length (m), 5-200.")] = 40.0,
        bends: Annotated[int, typer.Option(help="Number of bends.")] = 0,
        junctions: Annotated[int, typer.Option(help="Number of side branches.")] = 0,
        roughness: Annotated[float, typer.Option(help="Floor roughness, standard deviation (m).")] = 0.01,
        sand: Annotated[float, typer.Option(help="Fraction of the length covered with sand (0-1).")] = 0.3,
        obstacles: Annotated[float, typer.Option(help="Static obstacles per 10 m.")] = 1.0,
        hanging: Annotated[float, typer.Option(help="Hanging cables per 10 m.")] = 0.5,
        dynamic: Annotated[int, typer.Option(help="Number of moving obstacles.")] = 0,
        pits: Annotated[float, typer.Option(help="Pits and bumps per 10 m.")] = 1.0,
        slopes: Annotated[int, typer.Option(help="Number of slopes (ramps).")] = 1,
        name: Annotated[str | None, typer.Option(help="World name (default: gen-SEED-LENGTH).")] = None,
    ) -> None:
        """Generate a random trench world (same seed -> same world).

        Every option is bounded (GeneratorOptions: length 5-200 m, at most 6 bends, 4 junctions...);
        a value outside is an error (exit 2) naming the option, and every world written validates.
        """
        from trenchbot.sim.generator import generate_world

        world = generate_world(dict(
            seed=seed, length=length, bends=bends, junctions=junctions, roughness=roughness, sand_fraction=sand,
            obstacles_per_10m=obstacles, hanging_per_10m=hanging, dynamic=dynamic, pits_per_10m=pits, slopes=slopes,
            name=name,
        ))
        out.parent.mkdir(parents=True, exist_ok=True)
        world.save(out)
        typer.echo(f"wrote {out}: {world.name}, {world.main_length:.1f} m, {len(world.trench.sections)} sections, "
                   f"{len(world.obstacles)} obstacles, {len(world.hanging_cables)} hanging cables, "
                   f"{len(world.dynamic_obstacles)} moving")

    @world_app.command("show")
    def world_show(
        world: Annotated[str, typer.Argument(help="World YAML or built-in name.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="PNG to write.")],
    ) -> None:
        """Draw a world: top view (walls, brackets, obstacles, cables, water, sand) and floor profile."""
        from trenchbot.sim.plot import plot_world
        from trenchbot.sim.simulator import scene_for
        from trenchbot.sim.world import load_world

        scene = scene_for(load_world(world))
        plot_world(scene, out)
        typer.echo(f"wrote {out}")

    @world_app.command("map")
    def world_map(
        world: Annotated[str, typer.Argument(help="World YAML or built-in name.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Map YAML to write (PGM beside it).")],
        resolution: Annotated[float, typer.Option(help="Cell size (m).")] = 0.05,
        at_time: Annotated[float | None, typer.Option("--time", help="Include moving obstacles at this time (s).")] = None,
    ) -> None:
        """Export the ground-truth occupancy grid of what blocks the robot (ROS map_server format)."""
        from trenchbot.core.mapio import save_map
        from trenchbot.sim.gtmap import ground_truth_grid
        from trenchbot.sim.simulator import scene_for
        from trenchbot.sim.world import load_world

        if not MIN_MAP_RESOLUTION_M <= resolution <= MAX_MAP_RESOLUTION_M:
            raise ConfigError(f"resolution must be {MIN_MAP_RESOLUTION_M}-{MAX_MAP_RESOLUTION_M} m, got {resolution}",
                              key_path="resolution")
        if at_time is not None and not (math.isfinite(at_time) and at_time >= 0):
            raise ConfigError(f"--time must be finite and >= 0, got {at_time}", key_path="time")
        scene = scene_for(load_world(world))
        ny, nx = scene.raster.height.shape
        cells = math.ceil(nx * scene.raster.resolution / resolution) * math.ceil(ny * scene.raster.resolution / resolution)
        if cells > MAX_MAP_CELLS:
            raise ConfigError(f"{cells} cells at {resolution} m: at most {MAX_MAP_CELLS} (use a coarser --resolution)",
                              key_path="resolution")
        grid = ground_truth_grid(scene, resolution=resolution, t=at_time)
        out.parent.mkdir(parents=True, exist_ok=True)
        save_map(grid, out)
        occ = int((grid.data >= 65).sum())
        typer.echo(f"wrote {out}: {grid.width} x {grid.height} cells at {grid.resolution} m, {occ} occupied")

    @sim_app.command("record")
    def sim_record(
        world: Annotated[str, typer.Option("--world", "-w", help="World YAML or built-in name.")],
        duration: Annotated[float, typer.Option(help="Simulated seconds.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Bag folder to create.")],
        speed: Annotated[float, typer.Option(help="Driving speed along the centre line (m/s).")] = 0.2,
        seed: Annotated[int, typer.Option(help="Seed of every random stream.")] = 0,
        depth_rate: Annotated[float, typer.Option("--depth-rate", help="Depth camera rate (Hz).")] = 30.0,
        storage: Annotated[str, typer.Option(help="mcap or sqlite3.")] = "mcap",
        no_ir: Annotated[bool, typer.Option("--no-ir", help="Leave out the thermal camera.")] = False,
    ) -> None:
        """Drive the trench centre line and write every sensor stream to a ROS 2 bag (rosbags).

        Bounded: --duration at most 7200 s, --speed at most 2 m/s, --depth-rate at most 60 Hz.
        """
        from trenchbot.sim.record import record

        for key, value, top in (("duration", duration, MAX_RECORD_S), ("speed", speed, 2.0), ("depth_rate", depth_rate, 60.0)):
            if not (math.isfinite(value) and 0 < value <= top):
                raise ConfigError(f"--{key.replace('_', '-')} must be > 0 and <= {top:g}, got {value}", key_path=key)

        result = record(world, duration, out, speed=speed, seed=seed, depth_rate=depth_rate, storage=storage,
                        with_ir=not no_ir)
        typer.echo(jsonout.dumps(result.as_dict(), indent=2))

    @sim_app.command("snapshot")
    def sim_snapshot(
        world: Annotated[str, typer.Option("--world", "-w", help="World YAML or built-in name.")],
        at: Annotated[str, typer.Option("--at", help="X,Y,YAW: world position (m) and heading (deg).")],
        out: Annotated[Path, typer.Option("--out", "-o", help="JSON summary to write.")],
        pitch: Annotated[float | None, typer.Option(help="Pitch (deg, positive = nose down); default: from the floor.")] = None,
        roll: Annotated[float | None, typer.Option(help="Roll (deg); default: from the floor.")] = None,
        png: Annotated[Path | None, typer.Option("--png", help="Also draw the scan points (and fused points).")] = None,
        noise: Annotated[bool, typer.Option("--noise", help="Add sensor noise.")] = False,
        seed: Annotated[int, typer.Option(help="Noise seed.")] = 0,
    ) -> None:
        """What every sensor sees from one pose: raw scan, depth image summary (JSON), optional PNG."""
        from trenchbot.sim.simulator import snapshot

        x, y, yaw_deg = _parse_pose(at)
        snap = snapshot(world, x, y, math.radians(yaw_deg), pitch_deg=pitch, roll_deg=roll, noise=noise, seed=seed)
        summary = snap.summary()
        if png is not None:
            from trenchbot.sim.plot import plot_snapshot

            summary["png"] = plot_snapshot(snap, png)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, jsonout.dumps(summary, indent=1))
        typer.echo(f"wrote {out}: {summary['scan']['valid_beams']} valid beams, "
                   f"depth valid {summary['depth']['valid_fraction']:.1%}" + (f", {png}" if png else ""))
