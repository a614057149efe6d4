"""The paper's Table 2 in simulation: traditional vs proposed fusion in 10, 20 and 30 m channels.

``trenchbot eval table2 [--repeats 5] [--pairs 5] [--workers N] --out DIR``

For every channel length (the built-in ``straight-10/20/30`` worlds) there are ``pairs``
start/goal pairs and, for each pair, one dynamic obstacle (seeded): a worker who walks towards
the robot and stops on one side of the channel for the rest of the run, or a box that crosses
the channel once shortly before the robot gets there and stays by the far wall. Both appear on
the global path only after it was planned. Every (channel, pair, repeat) runs once per fusion
policy with the same world, start, goal and seed (the repeat changes the seed: sensor noise,
slip); runs go to a process pool with one worker per core.

Each run is the ``bench-nav`` profile with the case's world, the start as the SLAM origin, and the
goal; the global path is planned on the robot's own SLAM map (``Case.prior_map`` plans on the
world's ground-truth map instead, exported beside the world: then any SLAM drift along the trench
puts the robot and that map out of register). The figures are the ground-truth ones of the
``nav-monitor`` observer.

Outputs: ``results.csv`` (one row per run), ``table2.md`` (means per channel and policy beside the
paper's figures, and the overall reductions beside its 17.8 % and 6.5 %), ``sweep/`` (the harness's
sweep: manifest, results, report, and each run's world, map and run folder in ``artifacts/<run_id>/``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_open, atomic_write_text

CHANNELS = (10, 20, 30)
FUSIONS = ("traditional", "proposed")
PAPER = {
    "traditional": {"time_s": (79.4, 164.3, 240.7), "path_length_m": (12.2, 24.6, 35.7)},
    "proposed": {"time_s": (61.2, 131.6, 197.8), "path_length_m": (11.4, 21.8, 32.7)},
}
PAPER_REDUCTION = {"time_s": 17.8, "path_length_m": 6.5}
COLUMNS = (
    "channel_m", "pair", "repeat", "fusion", "success", "time_s", "path_length_m", "collisions",
    "min_clearance_m", "tracking_error_m", "tracking_error_max_m", "goal_error_m", "path_excess_m",
    "local_planner_calls", "replans",
    "status", "wall_s", "error",
)


@dataclass(frozen=True, slots=True)
class Case:
    """One run of the experiment."""

    channel_m: int
    pair: int
    repeat: int
    fusion: str
    seed: int
    start: tuple[float, float]  # (at, offset) in the channel, m
    goal: tuple[float, float]
    obstacle: dict[str, Any] = field(default_factory=dict)
    duration_s: float = 0.0
    profile: str = "bench-nav"
    overrides: tuple[str, ...] = ()
    prior_map: bool = False  # plan on the world's ground-truth map instead of the robot's SLAM map


def make_cases(
    *,
    pairs: int = 5,
    repeats: int = 5,
    channels: Sequence[int] = CHANNELS,
    fusions: Sequence[str] = FUSIONS,
    seed: int = 0,
    profile: str = "bench-nav",
    overrides: Sequence[str] = (),
) -> list[Case]:
    """The experiment's runs: channels x pairs x repeats x fusions (same pair -> same world for both)."""
    if pairs < 1 or repeats < 1:
        raise ConfigError(f"pairs and repeats must be at least 1 (got {pairs}, {repeats})")
    for fusion in fusions:
        if fusion not in FUSIONS:
            raise ConfigError(f"unknown fusion policy {fusion!r} (known: {', '.join(FUSIONS)})", key_path="fusion")
    cases = []
    for length in channels:
        if length not in CHANNELS:
            raise ConfigError(f"no built-in channel of {length} m (known: 10, 20, 30)", key_path="channels")
        for pair in range(pairs):
            rng = np.random.default_rng([seed, length, pair])
            start = (round(float(rng.uniform(0.6, 1.0)), 3), round(float(rng.uniform(-0.1, 0.1)), 3))
            goal = (round(float(length - rng.uniform(1.2, 1.8)), 3), round(float(rng.uniform(-0.1, 0.1)), 3))
            obstacle = _obstacle(rng, pair, start[0], goal[0])
            duration = 3.0 * (goal[0] - start[0]) / 0.2 + 60.0
            for repeat in range(repeats):
                run_seed = int(seed * 100_000 + length * 1000 + pair * 10 + repeat)
                for fusion in fusions:
                    cases.append(Case(length, pair, repeat, fusion, run_seed, start, goal, obstacle, duration,
                                      profile, tuple(overrides)))
    return cases


def _obstacle(rng: np.random.Generator, pair: int, start_at: float, goal_at: float) -> dict[str, Any]:
    """A dynamic obstacle for one start/goal pair, placed in the middle 30-70 % of the run."""
    at = round(float(start_at + (goal_at - start_at) * rng.uniform(0.3, 0.7)), 2)
    side = 1.0 if rng.random() < 0.5 else -1.0
    if pair % 2 == 0:  # a worker walks towards the robot and stays
        walk = float(rng.uniform(1.5, 3.0))
        return {
            "type": "cylinder", "motion": "stop", "at": round(min(at + walk, goal_at - 0.3), 2),
            "stop_at": at, "speed": -0.3, "offset": round(side * 0.33, 2), "radius": 0.15,
            "stop_duration": 10_000.0, "start_time": 0.0,
        }
    # a box crosses once, about when the robot is 2 m away, then stays by the far wall
    t_cross = max(0.0, (at - start_at - 2.0) / 0.2)
    far = round(side * 0.33, 2)
    return {
        "type": "box", "motion": "keyframes", "size": [0.3, 0.3, 0.5], "at": at, "offset": -far,
        "keyframes": [
            {"t": 0.0, "at": at, "offset": -far},
            {"t": round(t_cross, 2), "at": at, "offset": -far},
            {"t": round(t_cross + 2.0 * abs(far) / 0.3, 2), "at": at, "offset": far},
        ],
    }


# --------------------------------------------------------------------------- one run


def prepare_case(case: Case, folder: Path) -> tuple[Path, Path, tuple[float, float, float], tuple[float, float]]:
    """Write the case's world and prior map; returns (world, map, start pose, goal xy) in world coordinates."""
    import yaml
    from trenchbot.core.mapio import save_map
    from trenchbot.sim.gtmap import ground_truth_grid
    from trenchbot.sim.simulator import scene_for
    from trenchbot.sim.world import load_world

    folder.mkdir(parents=True, exist_ok=True)
    base = load_world(f"straight-{case.channel_m}")
    data = base.model_dump(mode="json")
    data["name"] = f"table2-{case.channel_m}m-pair{case.pair}"
    data["start"] = [case.start[0], case.start[1], 0.0]
    data["dynamic_obstacles"] = [case.obstacle] if case.obstacle else []
    world_path = folder / "world.yaml"
    atomic_write_text(world_path, yaml.safe_dump(data, sort_keys=False))
    world = load_world(world_path)
    scene = scene_for(world)
    map_path = folder / "map.yaml"
    if not map_path.is_file():
        save_map(ground_truth_grid(scene), map_path)  # static obstacles only: the moving one is new
    start = scene.start_pose()
    goal = scene.main.to_world(*case.goal)
    return world_path, map_path, start, (float(goal[0]), float(goal[1]))


def run_case(case: Case, out: Path) -> dict[str, Any]:
    """Run one case in this process; returns its results.csv row."""
    from trenchbot.core.profile import load_profile
    from trenchbot.core.runtime import Runtime

    name = f"{case.channel_m}m-p{case.pair}-r{case.repeat}-{case.fusion}"
    folder = out / "runs" / name
    row: dict[str, Any] = {k: None for k in COLUMNS}
    row.update(channel_m=case.channel_m, pair=case.pair, repeat=case.repeat, fusion=case.fusion)
    wall = time.perf_counter()
    try:
        world, prior, start, goal = prepare_case(case, out / "cases" / f"{case.channel_m}m-p{case.pair}")
        sets = [
            f"seed={case.seed}",
            f"fusion.type={case.fusion}",
            f"fusion.params.goal=[{goal[0]}, {goal[1]}]",
            f"fusion.params.initial_pose=[{start[0]}, {start[1]}, {start[2]}]",
            *([f"fusion.params.map={prior}"] if case.prior_map else []),
            f"mission.duration_s={case.duration_s}",
            *case.overrides,
        ]
        profile = load_profile(case.profile, sets, shortcuts={"world": str(world)})
        runtime = Runtime(profile, output_dir=folder)

        def stop_when_done(_elapsed: float, _total: float) -> None:
            if getattr(runtime.fusion, "finished", False):
                runtime.request_stop()

        summary = runtime.run(progress=stop_when_done).as_dict()
        for key in COLUMNS:
            if key in summary and key not in ("channel_m", "pair", "repeat", "fusion"):
                row[key] = summary[key]
        row["status"] = summary.get("status")
        row["error"] = summary.get("error")
    except Exception as exc:  # one failed run must not stop the experiment; it is a row with its error
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["success"] = False
    row["wall_s"] = round(time.perf_counter() - wall, 2)
    return row


# --------------------------------------------------------------------------- tables


def write_csv(rows: Iterable[dict[str, Any]], path: Path) -> None:
    with atomic_open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k) for k in COLUMNS})


def _mean(values: list[float]) -> float:
    good = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(np.asarray(good, dtype=float))) if good else math.nan


def succeeded(row: dict[str, Any]) -> bool:
    """Whether a run reached its goal (``success`` as a row holds it: a bool, or its text from results.csv)."""
    return row.get("success") in (True, "True", "true", 1)


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Means per (channel, fusion) over successful runs, plus success and collision counts."""
    table: dict[str, Any] = {}
    for length in sorted({r["channel_m"] for r in rows}):
        for fusion in FUSIONS:
            sel = [r for r in rows if r["channel_m"] == length and r["fusion"] == fusion]
            if not sel:
                continue
            ok = [r for r in sel if succeeded(r)]
            table[f"{length}:{fusion}"] = {
                "runs": len(sel),
                "successes": len(ok),
                "collisions": int(sum(int(r.get("collisions") or 0) for r in sel)),
                "time_s": _mean([float(r["time_s"]) for r in ok if r.get("time_s") is not None]),
                "path_length_m": _mean([float(r["path_length_m"]) for r in ok if r.get("path_length_m") not in (None, "")]),
                "path_excess_m": _mean([float(r["path_excess_m"]) for r in ok if r.get("path_excess_m") not in (None, "")]),
                "tracking_error_m": _mean(
                    [float(r["tracking_error_m"]) for r in ok if r.get("tracking_error_m") is not None]
                ),
                "min_clearance_m": min(
                    (float(r["min_clearance_m"]) for r in sel if r.get("min_clearance_m") is not None), default=math.nan
                ),
                "local_planner_calls": _mean([float(r.get("local_planner_calls") or 0) for r in sel]),
            }
    return table


def paired_differences(rows: Sequence[dict[str, Any]], metric: str) -> dict[int, tuple[int, float, float]]:
    """Proposed minus traditional ``metric`` per channel, paired by (pair, repeat) where both arrived.

    Returns ``{channel: (pairs, mean, half-width of the 95 % t interval)}``. The pairing removes what
    two runs of one mission share (world, start, goal, seed); a mean within its half-width of zero is
    no difference this experiment can resolve.
    """
    from scipy import stats

    runs = {(int(r["channel_m"]), int(r["pair"]), int(r["repeat"]), r["fusion"]): r for r in rows}
    out: dict[int, tuple[int, float, float]] = {}
    for length in sorted({key[0] for key in runs}):
        diffs = []
        for (n, pair, repeat, fusion), row in runs.items():
            other = runs.get((n, pair, repeat, "traditional"))
            if n != length or fusion != "proposed" or other is None or not (succeeded(row) and succeeded(other)):
                continue
            a, b = row.get(metric), other.get(metric)
            if a not in (None, "") and b not in (None, ""):
                diffs.append(float(a) - float(b))
        if len(diffs) >= 2:
            d = np.asarray(diffs)
            half = float(stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size))
            out[length] = (d.size, float(d.mean()), half)
        elif diffs:
            out[length] = (1, diffs[0], math.nan)
    return out


def reduction(table: dict[str, Any], metric: str) -> float:
    """The proposed fusion's overall reduction of ``metric`` (sum over channels, as the paper's %)."""
    lengths = sorted({int(k.split(":")[0]) for k in table})
    trad = [table.get(f"{n}:traditional", {}).get(metric, math.nan) for n in lengths]
    prop = [table.get(f"{n}:proposed", {}).get(metric, math.nan) for n in lengths]
    if not lengths or any(not math.isfinite(v) for v in trad + prop):
        return math.nan
    return 100.0 * (1.0 - sum(prop) / sum(trad))


PAIRED = (("time_s", "time (s)", 1.0, "{:+.2f} +- {:.2f}"), ("path_length_m", "path length (mm)", 1000.0,
          "{:+.1f} +- {:.1f}"), ("path_excess_m", "path excess over the chord (mm)", 1000.0, "{:+.1f} +- {:.1f}"))


def format_table(
    table: dict[str, Any], *, pairs: int, repeats: int, machine: str = "",
    paired: dict[str, dict[int, tuple[int, float, float]]] | None = None,
) -> str:
    """table2.md: means per channel and policy beside the paper's, reductions, verdicts, paired differences."""
    lengths = sorted({int(k.split(":")[0]) for k in table})

    def cell(n: int, fusion: str, metric: str, fmt: str = "{:.1f}", scale: float = 1.0) -> str:
        value = table.get(f"{n}:{fusion}", {}).get(metric, math.nan)
        return fmt.format(scale * value) if isinstance(value, (int, float)) and math.isfinite(value) else "-"

    def paper(n: int, fusion: str, metric: str) -> str:
        i = CHANNELS.index(n)
        return f"{PAPER[fusion][metric][i]:.1f}"

    lines = [
        f"# Table 2 in simulation ({pairs} start/goal pairs x {repeats} repeats per channel)",
        "",
        "Means over successful runs; paper figures (on site) in brackets.",
        "",
        "| channel (m) | fusion | runs | success | collisions | time (s) [paper] | path length (m) [paper] "
        "| path excess (mm) | tracking error (m) | min clearance (m) | local planner calls |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in lengths:
        for fusion in FUSIONS:
            entry = table.get(f"{n}:{fusion}")
            if entry is None:
                continue
            lines.append(
                f"| {n} | {fusion} | {entry['runs']} | {entry['successes']} | {entry['collisions']} "
                f"| {cell(n, fusion, 'time_s')} [{paper(n, fusion, 'time_s')}] "
                f"| {cell(n, fusion, 'path_length_m', '{:.2f}')} [{paper(n, fusion, 'path_length_m')}] "
                f"| {cell(n, fusion, 'path_excess_m', '{:.1f}', scale=1000.0)} "
                f"| {cell(n, fusion, 'tracking_error_m', '{:.3f}')} | {cell(n, fusion, 'min_clearance_m', '{:.3f}')} "
                f"| {cell(n, fusion, 'local_planner_calls', '{:.1f}')} |"
            )
    t_red, l_red = reduction(table, "time_s"), reduction(table, "path_length_m")
    lines += [
        "",
        "| reduction by the proposed fusion | simulation | paper |",
        "|---|---|---|",
        f"| time | {t_red:.1f} % | {PAPER_REDUCTION['time_s']} % |" if math.isfinite(t_red) else "| time | - | 17.8 % |",
        f"| path length | {l_red:.1f} % | {PAPER_REDUCTION['path_length_m']} % |"
        if math.isfinite(l_red)
        else "| path length | - | 6.5 % |",
    ]
    verdicts = []
    for n in lengths:
        tr, pr = table.get(f"{n}:traditional"), table.get(f"{n}:proposed")
        if tr and pr and all(math.isfinite(x[k]) for x in (tr, pr) for k in ("time_s", "path_length_m")):
            faster = pr["time_s"] <= tr["time_s"]
            shorter = pr["path_length_m"] <= tr["path_length_m"]
            verdicts.append(
                f"- {n} m: proposed {'no slower' if faster else 'SLOWER'} "
                f"({pr['time_s']:.1f} vs {tr['time_s']:.1f} s), {'no longer' if shorter else 'LONGER'} "
                f"({pr['path_length_m']:.2f} vs {tr['path_length_m']:.2f} m); collisions "
                f"{pr['collisions']} / {tr['collisions']}"
            )
    if verdicts:
        lines += ["", *verdicts]
    if paired:
        lines += [
            "",
            "Proposed minus traditional, paired by mission (both arrived), mean +- 95 % interval. The path "
            "excess is the path length minus the straight line from where the robot started to where it "
            "stopped: the policy's share of the length, apart from where the pose estimate stopped the robot.",
            "",
            "| channel (m) | missions | " + " | ".join(label for _, label, _, _ in PAIRED) + " |",
            "|---|---|" + "---|" * len(PAIRED),
        ]
        for n in lengths:
            counts = [paired.get(metric, {}).get(n) for metric, _, _, _ in PAIRED]
            if not any(counts):
                continue
            cells = [fmt.format(scale * c[1], scale * c[2]) if c else "-"
                     for c, (_, _, scale, fmt) in zip(counts, PAIRED, strict=True)]
            missions = max(c[0] for c in counts if c)
            lines.append(f"| {n} | {missions} | " + " | ".join(cells) + " |")
    if machine:
        lines += ["", f"Machine: {machine}."]
    return "\n".join(lines) + "\n"


def run_table2_suite(
    out: Path,
    *,
    pairs: int = 5,
    repeats: int = 5,
    channels: Sequence[int] = CHANNELS,
    workers: int | None = None,
    seed: int = 0,
    profile: str = "bench-nav",
    overrides: Sequence[str] = (),
) -> tuple[list[dict[str, Any]], str]:
    """``trenchbot eval table2``: the ``table2`` suite of the evaluation harness (resumable, one run id per
    case), then results.csv and table2.md in this experiment's own format from the harness's results.

    The sweep itself (manifest, results, artifacts, the harness's report) is in ``out/sweep``; running
    the command again resumes it.
    """
    from trenchbot.evaluation.cli import run_suite
    from trenchbot.evaluation.store import ResultStore

    sets = [
        f"seeds.count={repeats}",
        f"axes.pair={list(range(pairs))}",
        f"axes.channel_m={list(channels)}",
        f"params.scene_seed={seed}",
        f"profile={profile}",
        f"params.overrides={json.dumps(list(overrides))}",
    ]
    sweep_dir = out / "sweep"
    run_suite("suite:table2", out=sweep_dir, workers=workers, overrides=sets)
    store = ResultStore(sweep_dir)
    rows: list[dict[str, Any]] = []
    for run in store.read_manifest()["runs"]:
        point = run["point"]
        row: dict[str, Any] = {
            "channel_m": int(point["channel_m"]), "pair": int(point["pair"]), "repeat": int(run["seed"]),
            "fusion": point["fusion"],
        }
        result = store.read_result(run["run_id"])
        if result is None:
            error = store.read_error(run["run_id"]) or {}
            row.update(success=False, status="error", error=str(error.get("error") or "no result (interrupted)"))
        else:
            m = result["metrics"]
            row.update({key: m.get(key) for key in COLUMNS if key in m})
            # this table's time and length are those of every trial; aggregate() keeps the arrivals
            row.update(time_s=m.get("elapsed_s"), path_length_m=m.get("travelled_m"), error=m.get("failure"))
        rows.append(row)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "results.csv")
    paired = {metric: paired_differences(rows, metric) for metric, _, _, _ in PAIRED}
    text = format_table(aggregate(rows), pairs=pairs, repeats=repeats, machine=f"{os.cpu_count()} cores",
                        paired=paired)
    atomic_write_text(out / "table2.md", text)
    return rows, text


# --------------------------------------------------------------------------- CLI


def register_commands(app: Any) -> None:
    import typer
    from trenchbot.core.cli import subgroup

    group = subgroup(app, "eval", "Experiments and benchmarks")

    @group.command("table2")
    def table2_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
        repeats: Annotated[int, typer.Option(help="Repeats of every start/goal pair.")] = 5,
        pairs: Annotated[int, typer.Option(help="Start/goal pairs per channel.")] = 5,
        channels: Annotated[str, typer.Option(help="Channel lengths, comma separated (of 10, 20, 30).")] = "10,20,30",
        workers: Annotated[int | None, typer.Option(help="Parallel runs (default: one per core).")] = None,
        seed: Annotated[int, typer.Option(help="Seed of the start/goal pairs and obstacles.")] = 0,
        profile: Annotated[str, typer.Option(help="Navigation profile each run uses.")] = "bench-nav",
        overrides: Annotated[
            list[str] | None, typer.Option("--set", "-s", help="Profile override for every run (repeatable).")
        ] = None,
    ) -> None:
        """The paper's Table 2 in simulation: traditional vs proposed fusion, 10/20/30 m channels, in parallel.

        A shortcut for `trenchbot eval run suite:table2` (resumable: run it again to finish an
        interrupted sweep). Writes results.csv (one row per run) and table2.md (means beside the
        paper's figures); the sweep and the harness's report are under OUT/sweep.
        """
        try:
            lengths = [int(part) for part in channels.split(",") if part.strip()]
        except ValueError:
            raise ConfigError(f"--channels must be integers separated by commas, got {channels!r}") from None
        _, text = run_table2_suite(
            out, pairs=pairs, repeats=repeats, channels=lengths, workers=workers, seed=seed, profile=profile,
            overrides=list(overrides or []),
        )
        typer.echo(text)
        typer.echo(f"wrote {out / 'results.csv'} and {out / 'table2.md'}")
