"""``trenchbot plan`` (MovingAI scenarios or a ROS map), ``trenchbot eval movingai`` and ``trenchbot eval table1``.

The two ``eval`` commands are shortcuts for the evaluation harness's suites ``planners-movingai``
and ``table1`` (``trenchbot eval run suite:NAME``): their options become overrides of the suite,
so they resume like any sweep and share run ids with it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from trenchbot.core import jsonout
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
        typer.echo(jsonout.dumps(data, indent=2))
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
        typer.echo(jsonout.dumps(summary, indent=2))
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
        data: Annotated[Path | None, typer.Option(
            "--data", help="Folder with maps/ and scen/ (default: the suite's scenario files in the shared data, "
                           "$TRENCHBOT_SHARED_DATA/movingai).")] = None,
        planners: Annotated[list[str] | None, typer.Option(
            "--planner", "-p", help="Planner (repeatable; default astar and dijkstra).")] = None,
        sets: SetParams = None,
        sample: Annotated[int | None, typer.Option(
            "--sample", min=1, help="A seeded sample of N queries per file (default: every query).")] = None,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the sample and of RRT.")] = 0,
        out: Annotated[Path, typer.Option("--out", "-o", help="Sweep folder (results, report).")] = MOVINGAI_OUT,
        workers: Annotated[int | None, typer.Option("--workers", "-j", help="Runs in parallel (default: CPUs).")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object per planner and file.")] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ) -> None:
        """Check planners on every scenario file: optimal length (rel. error <= 1e-5) and legal paths.

        A shortcut for `trenchbot eval run suite:planners-movingai` (one run per planner and file; the
        options become overrides of the suite): resumable, finished runs are skipped when it is run
        again. Prints one line per planner and file; the harness's report is in OUT/report. Exit
        status 1 when an optimal planner (astar, dijkstra) misses the optimum, a query is not
        solved, a path is illegal or a run failed; 130 when interrupted (run it again to resume).
        """
        from trenchbot.evaluation.cli import echo_outcome, run_suite
        from trenchbot.evaluation.store import ResultStore

        names = list(planners or ["astar", "dijkstra"])
        params = parse_sets(sets)
        for name in dict.fromkeys(names):  # bad planner parameters: one error now, not one per run
            make_planner(name, params, seed)
        overrides = movingai_overrides(data=data, planners=names, params=params, sample=sample, seed=seed)
        outcome, report_dir = run_suite(MOVINGAI_SUITE, out=out, workers=workers, overrides=overrides, quiet=quiet)
        echo_outcome(outcome, report_dir, show_out_dir=True)
        store = ResultStore(out)
        rows = []
        bad = outcome.failed > 0
        for run in store.read_manifest()["runs"]:
            point = run["point"]
            result = store.read_result(run["run_id"])
            row: dict[str, Any] = {"planner": point["planner"], "scen": point["scen"], "seed": run["seed"]}
            if result is None:
                error = store.read_error(run["run_id"])
                row["error"] = f"{error.get('error_type')}: {error.get('message')}" if error else None
                failed = True
            else:
                row.update(result["metrics"])
                failed = movingai_failed(point["planner"], result["metrics"])
            bad |= failed
            row["fail"] = failed
            rows.append(row)
            if not as_json:
                typer.echo(_movingai_line(row))
        if as_json:
            typer.echo(jsonout.dumps(rows, indent=2))
        if outcome.interrupted:
            raise typer.Exit(130)
        if bad:
            raise typer.Exit(1)

    @evaluation.command("table1")
    def table1_cmd(
        seeds: Annotated[int, typer.Option(
            "--seeds", min=1, help="Seeds per planner and scene: RRT's random tree; the deterministic planners "
                                   "repeat the timing (the suite's seeds.count).")] = 10,
        repeats: Annotated[int, typer.Option(
            "--repeats", min=1, help="Timed plans per run after one warm-up; the run's time is their median "
                                     "(params.repeats).")] = 5,
        seed: Annotated[int, typer.Option("--seed", help="Scene seed: obstacle placement (params.scene_seed).")] = 0,
        scenes: Annotated[str, typer.Option(
            "--scenes", help="sim (simulated trench worlds) | grid (drawn grids) (params.scenes).")] = "sim",
        out: Annotated[Path, typer.Option(
            "--out", "-o", help="Sweep folder: results, report/, table1.md, table1.json.")] = TABLE1_OUT,
        png: Annotated[Path | None, typer.Option("--png", help="Also draw the scenes and paths.")] = None,
        workers: Annotated[int | None, typer.Option("--workers", "-j", help="Runs in parallel (default: CPUs).")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ) -> None:
        """The paper's Table 1 on three trench scenes: time, inflection points, collision risk.

        A shortcut for `trenchbot eval run suite:table1` (4 planners x 3 scenes x SEEDS runs; the
        options become overrides of the suite): resumable, finished runs are skipped when it is run
        again. Scenes: ground-truth grids of three simulated trench worlds (same layout, size, start
        and goal; different seeded obstacles), or with --scenes grid three drawn trench grids.
        Prints the table and writes it to OUT/table1.md (ours beside the paper's) and OUT/table1.json;
        the harness's report is in OUT/report. Exit status 1 when a run failed, 130 when interrupted.
        """
        from trenchbot.evaluation.cli import echo_outcome
        from trenchbot.plugins.planners.table1 import format_table, run_table1_suite

        outcome, table = run_table1_suite(out, seeds=seeds, repeats=repeats, scene_seed=seed, source=scenes,
                                          workers=workers, quiet=quiet, png=png)
        echo_outcome(outcome, None if table is None else out / "report", show_out_dir=True)
        if table is None:
            raise typer.Exit(130)
        typer.echo(format_table(table))
        typer.echo(f"wrote {out / 'table1.md'} and {out / 'table1.json'}" + (f"; drawing: {png}" if png else ""))
        if outcome.failed:
            raise typer.Exit(1)


MOVINGAI_SUITE = "suite:planners-movingai"
MOVINGAI_OUT = Path("runs") / "eval" / "planners-movingai"
TABLE1_OUT = Path("runs") / "eval" / "table1"
EXACT_PLANNERS = ("astar", "dijkstra")


def scenario_files(data: Path) -> dict[str, dict[str, str]]:
    """Every ``scen/*.scen`` under ``data`` with the map it names (in ``maps/``), as the suite's file groups."""
    from trenchbot.plugins.planners.scenarios import map_for_scen

    scen_dir = data / "scen"
    files = sorted(scen_dir.glob("*.scen")) if scen_dir.is_dir() else []
    if not files:
        raise ConfigError("no .scen files", source=str(scen_dir))
    groups: dict[str, dict[str, str]] = {}
    for scen in files:
        label = scen.name.removesuffix(".scen").removesuffix(".map")
        groups[label] = {"scen": str(scen.resolve()), "map": str(map_for_scen(scen, data / "maps").resolve())}
    return groups


def movingai_overrides(*, data: Path | None, planners: list[str], params: dict[str, Any], sample: int | None,
                       seed: int) -> list[str]:
    """The ``trenchbot eval movingai`` options as overrides of the ``planners-movingai`` suite."""
    sets = [f"axes.planner.values={json.dumps(planners)}", f"params.sample={json.dumps(sample)}", f"seeds=[{seed}]"]
    if params:
        sets.append(f"params.planner_params={json.dumps(params)}")
    if data is not None:
        sets.append(f"axes.scen.values={json.dumps(scenario_files(data))}")
    return sets


def movingai_failed(planner: str, metrics: dict[str, Any]) -> bool:
    """An illegal path or an unsolved query; for an optimal planner also a length off the optimum."""
    queries = int(metrics.get("queries") or 0)
    failed = int(metrics.get("illegal") or 0) > 0 or int(metrics.get("found") or 0) < queries
    if planner in EXACT_PLANNERS:
        failed |= int(metrics.get("optimal_matches") or 0) < queries
    return failed


def _movingai_line(row: dict[str, Any]) -> str:
    head = f"{row['planner']:15s} {row['scen']:34s}"
    if "error" in row:
        return f"{head} FAILED RUN: {row['error']}" if row["error"] else f"{head} not run yet"

    def num(key: str, fmt: str) -> str:
        value = row.get(key)
        return "-" if value is None else format(value, fmt)

    return (f"{head} {row['queries']:6d} queries  found {row['found']:6d}  optimal {row['optimal_matches']:6d}  "
            f"max rel err {num('max_rel_error', '.1e')}  illegal {row['illegal']}  cuts {row['corner_cuts']}  "
            f"ratio {num('length_ratio_mean', '.4f')}/{num('length_ratio_max', '.4f')}  fallbacks {row['fallbacks']}  "
            f"median {num('median_ms', '.3f')} ms" + ("  FAIL" if row["fail"] else ""))
