"""``trenchbot plan`` (MovingAI scenarios or a ROS map), ``trenchbot eval movingai`` and ``trenchbot eval table1``."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from trenchbot.core.errors import ConfigError

PlannerOption = Annotated[str, typer.Option("--planner", "-p", help="dijkstra | astar | improved-astar | forward-astar | rrt")]
SetParams = Annotated[
    list[str] | None,
    typer.Option("--set", "-s", metavar="KEY=VALUE", help="Planner parameter (YAML value), e.g. smooth=true. Repeatable."),
]


def parse_sets(sets: list[str] | None) -> dict[str, Any]:
    """``["a=1", "b=true"]`` -> ``{"a": 1, "b": True}``; a :class:`ConfigError` names a malformed item."""
    import yaml

    params: dict[str, Any] = {}
    for item in sets or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            params[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key.strip()}: value {value!r} is not valid YAML") from None
    return params


def make_planner(name: str, params: dict[str, Any], seed: int = 0, robot: Any = None) -> Any:
    """A configured, active grid planner by registered name."""
    from trenchbot.core.context import RuntimeContext
    from trenchbot.core.plugin import PluginKind
    from trenchbot.core.registry import default_registry
    from trenchbot.plugins.planners.base import GridPlanner

    cls = default_registry().get_typed(PluginKind.PLANNER, name, GridPlanner)
    planner = cls(params, context=RuntimeContext(seed=seed, robot=robot), instance_id=name)
    planner.setup()
    return planner


def parse_point(text: str, label: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--{label} expects X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"--{label} must be finite, got {text!r}")
    return x, y


def _plan_scen(map_path: Path, scen: Path, planner_name: str, params: dict[str, Any], limit: int | None,
               sample: int | None, seed: int, out: Path | None, as_json: bool) -> None:
    from trenchbot.plugins.planners.scenarios import run_scenario

    planner = make_planner(planner_name, params, seed)
    handle = open(out, "w") if out else None  # noqa: SIM115 - closed below
    try:
        summary = run_scenario(planner, map_path, scen, limit=limit, sample=sample, seed=seed, out=handle)
    finally:
        if handle:
            handle.close()
    data = summary.as_dict()
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    typer.echo(
        f"{data['scen']} [{planner_name}]: {data['found']}/{data['queries']} found, "
        f"{data['optimal_matches']} at the optimum (max rel. error {data['max_rel_error']:.2e}), "
        f"{data['illegal']} illegal, {data['corner_cuts']} corner cuts, {data['fallbacks']} fallbacks, "
        f"length/optimal mean {data['length_ratio_mean']:.4f} max {data['length_ratio_max']:.4f}, "
        f"median {data['median_ms']:.3f} ms"
    )
    for line in data["failures"][:5]:
        typer.echo(f"  {line}")


def _plan_ros(map_path: Path, planner_name: str, params: dict[str, Any], start: str | None, goal: str | None,
              seed: int, png: Path | None, as_json: bool) -> None:
    from trenchbot.core.mapio import load_map
    from trenchbot.core.messages import Pose2D

    if start is None or goal is None:
        raise ConfigError("a ROS map needs --start X,Y and --goal X,Y (metres); a .map needs --scen")
    grid = load_map(map_path)
    planner = make_planner(planner_name, params, seed)
    sx, sy = parse_point(start, "start")
    gx, gy = parse_point(goal, "goal")
    result = planner.plan(grid, Pose2D(sx, sy), Pose2D(gx, gy))
    summary = {
        "found": result.found, "length_m": result.length, "time_ms": result.time_ms, "expanded": result.expanded,
        "inflections": result.inflections, "min_clearance_m": result.min_clearance,
        "corner_cuts": result.corner_cuts, "fallback_used": result.fallback_used, "reason": result.reason,
        "costmap_ms": result.stats.get("costmap_ms"),
        "path": result.path.points.round(4).tolist() if result.path is not None else [],
    }
    if png is not None:
        from trenchbot.plugins.planners.drawing import draw_plan

        draw_plan(grid, planner.costmap(grid), result, (sx, sy), (gx, gy), png, title=planner_name)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif result.found:
        typer.echo(f"{planner_name}: path of {summary['length_m']:.3f} m, {len(summary['path'])} waypoints, "
                   f"{result.inflections} inflections, clearance {result.min_clearance:.3f} m, "
                   f"{result.corner_cuts} corner cuts, {result.time_ms:.2f} ms"
                   + (f" ({result.reason})" if result.reason else ""))
    else:
        typer.echo(f"{planner_name}: no path: {result.reason}")
    if png is not None:
        typer.echo(f"drawing: {png}")
    if not result.found:
        raise typer.Exit(1)


def register_commands(app: typer.Typer) -> None:
    from trenchbot.core.cli import subgroup

    @app.command("plan")
    def plan_cmd(
        map_path: Annotated[Path, typer.Argument(help="MovingAI .map (with --scen) or ROS map .yaml (with --start/--goal)")],
        scen: Annotated[Path | None, typer.Option("--scen", help="MovingAI .scen file of queries")] = None,
        planner: PlannerOption = "astar",
        sets: SetParams = None,
        limit: Annotated[int | None, typer.Option("--limit", min=1, help="only the first N queries")] = None,
        sample: Annotated[int | None, typer.Option("--sample", min=1, help="a seeded sample of N queries")] = None,
        seed: Annotated[int, typer.Option("--seed", help="seed (RRT, --sample)")] = 0,
        out: Annotated[Path | None, typer.Option("--out", "-o", help="JSON lines, one object per query")] = None,
        start: Annotated[str | None, typer.Option("--start", help="X,Y in metres (ROS map)")] = None,
        goal: Annotated[str | None, typer.Option("--goal", help="X,Y in metres (ROS map)")] = None,
        png: Annotated[Path | None, typer.Option("--png", help="draw the map, costmap and path (ROS map)")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="summary as JSON")] = False,
    ) -> None:
        """Plan on a MovingAI map over a scenario file, or on a ROS map between two points.

        MovingAI: writes one JSON object per query to --out (cells as x = column, y = row) and prints
        how many matched the optimum, how many paths were illegal, the length ratio and median time.
        ROS map (map_server YAML): plans on the costmap inflated by the robot's inscribed radius.
        """
        if not map_path.is_file():
            raise ConfigError("map file not found", source=str(map_path))
        params = parse_sets(sets)
        if scen is not None:
            if not scen.is_file():
                raise ConfigError("scenario file not found", source=str(scen))
            _plan_scen(map_path, scen, planner, params, limit, sample, seed, out, as_json)
        elif map_path.suffix.lower() in (".yaml", ".yml"):
            _plan_ros(map_path, planner, params, start, goal, seed, png, as_json)
        else:
            raise ConfigError("a MovingAI .map needs --scen SCEN; a ROS map must be a .yaml", source=str(map_path))

    evaluation = subgroup(app, "eval", "Experiments and benchmarks")

    @evaluation.command("movingai")
    def movingai_cmd(
        data: Annotated[Path, typer.Option("--data", help="folder with maps/ and scen/")] = Path("../shared/data/movingai"),
        planners: Annotated[list[str] | None, typer.Option("--planner", "-p", help="repeatable; default astar and dijkstra")] = None,
        sets: SetParams = None,
        sample: Annotated[int | None, typer.Option("--sample", min=1, help="seeded sample per file (default: all)")] = None,
        seed: Annotated[int, typer.Option("--seed")] = 0,
        as_json: Annotated[bool, typer.Option("--json")] = False,
    ) -> None:
        """Check planners on every scenario file: optimal length (rel. error <= 1e-5) and legal paths.

        Exit status 1 when an optimal planner (astar, dijkstra) misses the optimum or a path is illegal.
        """
        from trenchbot.plugins.planners.scenarios import map_for_scen, run_scenario

        scen_dir = data / "scen"
        files = sorted(scen_dir.glob("*.scen")) if scen_dir.is_dir() else []
        if not files:
            raise ConfigError("no .scen files", source=str(scen_dir))
        params = parse_sets(sets)
        rows = []
        bad = False
        for name in planners or ["astar", "dijkstra"]:
            planner = make_planner(name, params, seed)
            for scen in files:
                summary = run_scenario(planner, map_for_scen(scen, data / "maps"), scen, sample=sample, seed=seed).as_dict()
                rows.append(summary)
                exact = name in ("astar", "dijkstra")
                failed = summary["illegal"] > 0 or summary["found"] < summary["queries"]
                failed |= exact and summary["optimal_matches"] < summary["queries"]
                bad |= failed
                if not as_json:
                    typer.echo(
                        f"{name:15s} {scen.name:34s} {summary['queries']:6d} queries  found {summary['found']:6d}  "
                        f"optimal {summary['optimal_matches']:6d}  max rel err {summary['max_rel_error']:.1e}  "
                        f"illegal {summary['illegal']}  cuts {summary['corner_cuts']}  "
                        f"ratio {summary['length_ratio_mean']:.4f}/{summary['length_ratio_max']:.4f}  "
                        f"fallbacks {summary['fallbacks']}  median {summary['median_ms']:.3f} ms"
                        + ("  FAIL" if failed else "")
                    )
                    sys.stdout.flush()
        if as_json:
            typer.echo(json.dumps(rows, indent=2))
        if bad:
            raise typer.Exit(1)

    @evaluation.command("table1")
    def table1_cmd(
        seeds: Annotated[int, typer.Option("--seeds", min=1, help="RRT seeds per scene")] = 30,
        repeats: Annotated[int, typer.Option("--repeats", min=1, help="timed runs per deterministic planner")] = 20,
        seed: Annotated[int, typer.Option("--seed", help="scene seed")] = 0,
        out: Annotated[Path | None, typer.Option("--out", "-o", help="write the table as JSON")] = None,
        png: Annotated[Path | None, typer.Option("--png", help="draw the scenes and paths")] = None,
        scenes: Annotated[str, typer.Option("--scenes", help="sim (simulated trench worlds) | grid (drawn grids)")] = "sim",
    ) -> None:
        """The paper's Table 1 on three trench scenes: time, inflection points, collision risk.

        Scenes: ground-truth grids of three simulated trench worlds (same layout, size, start and
        goal; different seeded obstacles), or with --scenes grid three drawn trench grids.
        """
        from trenchbot.plugins.planners.table1 import format_table, run_table1

        if scenes not in ("sim", "grid"):
            raise ConfigError(f"--scenes must be sim or grid, got {scenes!r}")
        table = run_table1(rrt_seeds=seeds, repeats=repeats, scene_seed=seed, png=png, source=scenes)
        typer.echo(format_table(table))
        if out is not None:
            out.write_text(json.dumps(table, indent=2, default=float))
            typer.echo(f"written: {out}")
