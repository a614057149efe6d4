"""``trenchbot slam LOG`` (one log through the pipeline) and ``trenchbot eval fig13`` (the paper's sweep).

``slam`` picks the replay profile from the log's kind (CARMEN ``.clf``/``.log`` -> ``replay-carmen``,
anything else -> ``replay-bag``), points its ``log`` device at the file, runs the runtime to the
end of the log and writes ``trajectory.tum``, ``map.pgm`` + ``map.yaml``, ``metrics.json`` and the
resolved ``profile.yaml`` (plus the runtime's ``run.json``) to ``--out``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from trenchbot.core import jsonout
from trenchbot.core.errors import ConfigError, LogFormatError, SlamError
from trenchbot.core.fileio import atomic_savefig, atomic_write_text
from trenchbot.core.mapio import save_map
from trenchbot.core.messages import LaserScan, OccupancyGrid, Pose2D, stamp_of
from trenchbot.plugins.slam.evaluation import (
    ate,
    path_length,
    read_relations,
    rpe_per_metre,
    score_relations,
    write_tum,
)
from trenchbot.plugins.slam.geometry import compose, wrap
from trenchbot.plugins.slam.grid_map import LogOddsGrid

console = Console()
err_console = Console(stderr=True)

CARMEN_SUFFIXES = (".clf", ".log", ".carmen", ".gfs")


def log_kind(path: Path) -> str:
    return "carmen" if path.suffix.lower() in CARMEN_SUFFIXES else "bag"


def run_log(
    log: Path,
    *,
    profile: str | None = None,
    slam: str | None = None,
    sets: list[str] | None = None,
    scan_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    relations: Path | None = None,
    out: Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Run one log through the runtime; returns the metrics (and writes the outputs when ``out`` is set)."""
    from trenchbot.core.profile import load_profile
    from trenchbot.core.runtime import Runtime

    log = Path(log)
    if not log.exists():
        raise LogFormatError(f"{log}: no such log")
    kind = log_kind(log)
    profile = profile or ("replay-carmen" if kind == "carmen" else "replay-bag")
    overrides = [f"devices.log.params.path={json.dumps(str(log))}", "mission.duration_s=1.0e9"]
    if kind == "bag":
        for key, value in (("scan_topic", scan_topic), ("imu_topic", imu_topic), ("odom_topic", odom_topic)):
            if value:
                overrides.append(f"devices.log.params.{key}={json.dumps(value)}")
    elif scan_topic or imu_topic or odom_topic:
        raise ConfigError("--scan-topic/--imu-topic/--odom-topic apply to bags, not CARMEN logs", source=str(log))
    if slam:
        overrides.append(f"slam={json.dumps({'type': slam})}")
    overrides += list(sets or [])
    prof = load_profile(profile, overrides)
    if "log" not in prof.devices:
        raise ConfigError(f"profile {prof.name!r} has no device named 'log' to replay {log} with", source=profile)
    if prof.slam is None:
        raise ConfigError(f"profile {prof.name!r} has no slam plugin", source=profile)
    runtime = Runtime(prof, output_dir=out)
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    show = progress and sys.stderr.isatty()
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
                  TimeElapsedColumn(), console=err_console, disable=not show) as bar:
        task = bar.add_task(f"slam {log.name}", total=None)

        def on_progress(elapsed: float, _total: float) -> None:
            device = runtime.instances.get("log")
            duration = getattr(device, "duration", None)
            bar.update(task, completed=elapsed, total=duration or None)

        summary = runtime.run(progress=on_progress)
    if summary.status == "error":
        error = summary.error or "unknown error"
        if str(log) in error:  # the replay device refused the log: a bad-input error (exit status 2)
            raise LogFormatError(error)
        raise SlamError(f"run of {log} failed: {error}")
    device = runtime.instances["log"]
    _require_usable_scan(log, device)
    engine_slam = runtime.slam
    assert engine_slam is not None
    finish = getattr(engine_slam, "finish", None)
    if callable(finish):
        finish()
    traj = engine_slam.trajectory()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    offset = float(getattr(device, "time_offset", 0.0))
    stamps = np.array([p.header.stamp for p in traj]) + offset
    poses = np.array([[p.pose.x, p.pose.y, p.pose.yaw] for p in traj]).reshape(-1, 3)
    grid = engine_slam.map()
    metrics: dict[str, Any] = {
        "log": str(log),
        "profile": prof.name,
        "slam": prof.slam.type,
        "status": summary.status,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "log_duration_s": float(getattr(device, "duration", 0.0)),
        "slam_metrics": engine_slam.metrics(),
        "input": _input_stats(device),
        "trajectory_poses": len(traj),
    }
    scans_in = sum(1 for m in getattr(device, "messages", []) if isinstance(m, LaserScan))
    metrics["scans_in_log"] = scans_in
    if relations is not None:
        metrics["relations"] = score_relations(stamps, poses, read_relations(relations))
    gt = getattr(device, "ground_truth", None)
    if gt is not None and len(gt) >= 2:
        metrics["ground_truth"] = score_ground_truth(stamps - offset, poses, gt, grid, device, runtime.context.robot)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_tum(out / "trajectory.tum", stamps, poses)
        save_map(grid, out / "map.yaml")
        atomic_write_text(out / "metrics.json", jsonout.dumps(metrics, indent=2, default=_json_default))
    return metrics


def _require_usable_scan(log: Path, device: Any) -> None:
    """:class:`LogFormatError` when the replayed log held no laser scan with a valid range (docs/slam.md)."""
    messages = getattr(device, "messages", None)
    if messages is None:
        return
    scans = [m for m in messages if isinstance(m, LaserScan)]
    if not any(np.isfinite(np.asarray(m.ranges, dtype=np.float64)).any() for m in scans):
        first = ""
        stats = _input_stats(device)
        problems = stats.get("first_skipped") or stats.get("first_problems") or []
        if problems:
            first = f"; first problem: {problems[0]}"
        raise LogFormatError(f"{log}: no usable laser scan: {len(scans)} scans, none with a valid range{first}")


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _input_stats(device: Any) -> dict[str, Any]:
    stats = getattr(device, "stats", None)
    out: dict[str, Any] = {}
    if stats is not None and hasattr(stats, "summary"):
        out = dict(stats.summary())
    topics = getattr(device, "topics", None)
    if topics:
        out["topics"] = dict(topics)
    return out


# --------------------------------------------------------------------------- ground truth scoring


def interpolate_pose(gt: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Ground-truth (stamp, x, y, yaw) rows interpolated at stamps ``t``."""
    yaw = np.unwrap(gt[:, 3])
    return np.column_stack((np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2]),
                            wrap(np.interp(t, gt[:, 0], yaw))))


def map_extent(grid: OccupancyGrid, origin: np.ndarray, axis: np.ndarray, *, threshold: int = 65) -> float:
    """Length of the occupied cells along ``axis`` through ``origin`` (0.5 to 99.5 percentile)."""
    rows, cols = np.nonzero(grid.occupied_mask(threshold))
    if rows.size < 10:
        return float("nan")
    xy = grid.cell_centres(rows, cols)
    s = (xy - origin) @ axis
    lo, hi = np.percentile(s, [0.5, 99.5])
    return float(hi - lo)


def score_ground_truth(stamps: np.ndarray, poses: np.ndarray, gt: np.ndarray, grid: OccupancyGrid, device: Any,
                       robot: Any) -> dict[str, float]:
    """ATE, RPE per metre, path and map length errors against a simulator's ground-truth topic.

    The map length error compares the extent of our map along the trench axis with that of a
    reference map drawn from the same log's scans at the ground-truth poses (every 0.2 m).
    """
    inside = (stamps >= gt[0, 0]) & (stamps <= gt[-1, 0])
    est = poses[inside]
    truth = interpolate_pose(gt, stamps[inside])
    out: dict[str, float] = {"poses_scored": int(inside.sum())}
    if inside.sum() < 2:
        return out
    out["ate_m"] = ate(est[:, :2], truth[:, :2])
    out.update(rpe_per_metre(est, truth, 1.0))
    true_len, est_len = path_length(truth[:, :2]), path_length(est[:, :2])
    out["path_length_true_m"] = true_len
    out["path_length_error"] = est_len / true_len - 1.0 if true_len > 0 else float("nan")
    # reference map at the true poses, same scans
    mount = robot.mount("lidar").transform()
    lidar = np.array([mount.x, mount.y, mount.attitude.yaw])
    reference = LogOddsGrid(grid.resolution, max_hit_range=20.0)
    last: np.ndarray | None = None
    scans = [m for m in getattr(device, "messages", []) if isinstance(m, LaserScan)]
    for scan in scans:
        t = stamp_of(scan)
        if t < gt[0, 0] or t > gt[-1, 0]:
            continue
        p = interpolate_pose(gt, np.array([t]))[0]
        if last is not None and math.hypot(p[0] - last[0], p[1] - last[1]) < 0.2:
            continue
        last = p
        s = compose(p, lidar)
        reference.insert_scan(Pose2D(float(s[0]), float(s[1]), float(s[2])), scan)
    ref_grid = reference.to_occupancy_grid()
    # trench axis: principal direction of the true path, in each map's own frame
    d = truth[-1, :2] - truth[0, :2]
    axis_true = d / max(np.linalg.norm(d), 1e-9)
    de = est[-1, :2] - est[0, :2]
    axis_est = de / max(np.linalg.norm(de), 1e-9)
    ref_len = map_extent(ref_grid, truth[0, :2], axis_true)
    est_len_map = map_extent(grid, est[0, :2], axis_est)
    out["map_length_true_m"] = ref_len
    out["map_length_m"] = est_len_map
    out["map_length_error"] = est_len_map / ref_len - 1.0 if ref_len > 0 else float("nan")
    return out


# --------------------------------------------------------------------------- CLI


def _print_metrics(metrics: dict[str, Any], out: Path | None) -> None:
    table = Table(title=f"slam {Path(metrics['log']).name} ({metrics['slam']})", show_header=False)
    table.add_column("key")
    table.add_column("value")
    sm = metrics["slam_metrics"]
    rows = [
        ("scans in / poses out", f"{metrics['scans_in_log']} / {metrics['trajectory_poses']}"),
        ("wall time", f"{metrics['wall_time_s']:.1f} s (cpu {metrics['cpu_time_s']:.1f} s) for "
                      f"{metrics['log_duration_s']:.0f} s of log"),
        ("keyframes", str(sm.get("keyframes"))),
        ("failures / degraded spells", f"{sm.get('failures')} / {sm.get('degraded_spells', 0)}"),
        ("loop closures", str(sm.get("loop_closures"))),
    ]
    st = sm.get("scan_time_ms")
    if st:
        rows.append(("per-scan time", f"median {st['median']:.1f} ms, p99 {st['p99']:.1f} ms"))
    for note in sm.get("notes", []):
        rows.append(("note", note))
    skipped = metrics["input"].get("skipped_lines") or sum(metrics["input"].get("skipped", {}).values() or [0])
    if skipped:
        rows.append(("input problems", f"{skipped} skipped: {'; '.join(metrics['input'].get('first_skipped', metrics['input'].get('first_problems', [])))}"))
    rel = metrics.get("relations")
    if rel:
        rows.append(("relations trans", f"{rel['trans_mean_m']:.4f} +- {rel['trans_std_m']:.4f} m ({rel['matched']}/{rel['relations']})"))
        rows.append(("relations rot", f"{rel['rot_mean_deg']:.3f} +- {rel['rot_std_deg']:.3f} deg"))
    gt = metrics.get("ground_truth")
    if gt and "ate_m" in gt:
        rows.append(("ATE", f"{gt['ate_m']:.3f} m"))
        rows.append(("RPE / m", f"{gt['rpe_trans_m']:.3f} m, {gt['rpe_rot_deg']:.2f} deg"))
        rows.append(("map length error", f"{100 * gt['map_length_error']:+.2f} %"))
    if out is not None:
        rows.append(("output", str(out)))
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)


FIG13_SUITE = "suite:fig13"
#: the finer (theta, tau, K) grid ``trenchbot eval fig13`` adds to the suite's settings (unless --no-fine)
FIG13_FINE = [(theta, tau, k) for theta in (2.0, 3.0, 5.0, 7.0) for tau in (0.1, 0.2, 0.3) for k in (5, 10)]
FIG13_COLUMNS = ("setting", "slam", "ate_m", "map_length_error", "rpe_trans_m", "keyframes", "failures",
                 "degraded_spells", "wall_s", "error")

ROUGH_WORLD = """\
name: rough-30
description: 30 m channel with rough floor, slopes, bumps and pits (SLAM evaluation, issue 6).
seed: 31
trench:
  width: 1.2
  depth: 1.5
  sections:
    - {type: straight, length: 32}
floor:
  roughness: {amplitude: 0.004, correlation: 0.3}
  slopes:
    - {at: 6.0, length: 2.0, angle_deg: 8}
    - {at: 8.0, length: 2.0, angle_deg: -8}
    - {at: 18.0, length: 1.5, angle_deg: 12}
    - {at: 19.5, length: 1.5, angle_deg: -12}
  bumps:
    - {at: 4.0, offset: 0.1, radius: 0.25, height: 0.05}
    - {at: 13.0, offset: -0.1, radius: 0.3, height: 0.06}
    - {at: 25.0, offset: 0.0, radius: 0.25, height: 0.07}
  pits:
    - {at: 11.0, offset: 0.05, radius: 0.3, depth: 0.05}
    - {at: 23.0, offset: -0.05, radius: 0.3, depth: 0.06}
brackets:
  spacing: 1.0
  start: 0.5
  heights: [0.3, 0.6, 0.9, 1.2]
  depth: 0.2
start: [1.0, 0.0, 0.0]
"""


def record_rough_bag(out: Path, *, duration: float = 160.0, seed: int = 0) -> Path:
    """Record the rough 30 m trench with ``trenchbot sim record`` (the simulator's own command)."""
    import subprocess

    out.parent.mkdir(parents=True, exist_ok=True)
    world = out.parent / "rough-30.yaml"
    atomic_write_text(world, ROUGH_WORLD)
    cmd = [sys.executable, "-m", "trenchbot.core.cli", "sim", "record", "--world", str(world),
           "--duration", str(duration), "--out", str(out), "--seed", str(seed), "--no-ir", "--depth-rate", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SlamError(f"trenchbot sim record failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    return out


def register_commands(app: typer.Typer) -> None:
    from trenchbot.core.cli import subgroup

    @app.command("slam")
    def slam_cmd(
        log: Annotated[Path, typer.Argument(help="CARMEN log (.clf/.log) or ROS 1 / ROS 2 bag.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
        profile: Annotated[str | None, typer.Option(help="Profile (default: replay-carmen or replay-bag).")] = None,
        slam: Annotated[str | None, typer.Option(help="SLAM plugin: adaptive, fixed-keyframe, kiss-icp, dead-reckoning.")] = None,
        overrides: Annotated[list[str] | None, typer.Option("--set", "-s", help="Profile override key.path=value.")] = None,
        relations: Annotated[Path | None, typer.Option(help="Kümmerle relations file to score against.")] = None,
        scan_topic: Annotated[str | None, typer.Option(help="Laser topic of a bag.")] = None,
        imu_topic: Annotated[str | None, typer.Option(help="IMU topic of a bag.")] = None,
        odom_topic: Annotated[str | None, typer.Option(help="Odometry topic of a bag.")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or table.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print metrics.json to stdout.")] = False,
    ) -> None:
        """Run one log through the SLAM pipeline: trajectory.tum, map.pgm/yaml, metrics.json, profile.yaml."""
        metrics = run_log(log, profile=profile, slam=slam, sets=overrides, scan_topic=scan_topic,
                          imu_topic=imu_topic, odom_topic=odom_topic, relations=relations, out=out,
                          progress=not quiet)
        if as_json:
            typer.echo(jsonout.dumps(metrics, indent=2, default=_json_default))
        elif not quiet:
            _print_metrics(metrics, out)

    grp = subgroup(app, "eval", "Experiments and benchmarks")

    @grp.command("fig13")
    def fig13_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help="Sweep folder: results, report/, fig13.csv/.json/.png.")],
        bag: Annotated[Path | None, typer.Option(help="Simulated bag to replay (default: record the rough 30 m trench).")] = None,
        fine: Annotated[bool, typer.Option(help="Add the finer (theta, tau, K) grid to the suite's settings.")] = True,
        baselines: Annotated[bool, typer.Option(help="Also run fixed-keyframe and kiss-icp.")] = True,
        duration: Annotated[float, typer.Option(help="Seconds to record when no bag is given (params.bag_duration_s).")] = 160.0,
        seed: Annotated[int, typer.Option(help="Simulator seed when recording (params.bag_seed).")] = 0,
        workers: Annotated[int | None, typer.Option("--workers", "-j", help="Replays in parallel (default: CPUs).")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or table.")] = False,
    ) -> None:
        """The paper's Figure 13: map length error and ATE over (theta, tau, K) on one simulated bag.

        A shortcut for `trenchbot eval run suite:fig13`: the suite's 8 settings plus, unless
        --no-fine, the finer grid theta 2/3/5/7 x tau 0.1/0.2/0.3 x K 5/10 (29 replays; with
        --no-fine exactly the suite); --no-baselines drops fixed-keyframe and kiss-icp. Resumable:
        finished replays are skipped when it is run again. Without --bag the rough 30 m
        trench is recorded once into OUT/cache/. Writes OUT/fig13.csv, OUT/fig13.json and
        OUT/fig13.png from the suite's results; the harness's report is in OUT/report. Exit status 1
        when a replay failed, 130 when interrupted.
        """
        outcome, rows, used_bag = run_fig13_suite(out, bag=bag, fine=fine, baselines=baselines, duration=duration,
                                                  seed=seed, workers=workers, quiet=quiet)
        from trenchbot.evaluation.cli import echo_outcome

        echo_outcome(outcome, None)
        if rows is None:  # interrupted (echo_outcome said how to resume)
            raise typer.Exit(130)
        if not quiet:
            table = Table(title=f"Figure 13 sweep on {used_bag}")
            for h in ("setting", "slam", "ate_m", "map_length_error", "keyframes", "failures", "degraded_spells"):
                table.add_column(h)
            for r in rows:
                if r["error"]:
                    table.add_row(r["setting"], r["slam"], "failed", r["error"][:60], "", "", "")
                    continue
                table.add_row(r["setting"], r["slam"], _fmt(r["ate_m"], "{:.3f}"),
                              _fmt(r["map_length_error"], "{:+.2%}"), str(r["keyframes"]), str(r["failures"]),
                              str(r["degraded_spells"]))
            console.print(table)
        typer.echo(f"wrote {out / 'fig13.csv'}, {out / 'fig13.json'}, {out / 'fig13.png'}; report {out / 'report'}")
        if outcome.failed:
            raise typer.Exit(1)


def fig13_points(*, fine: bool = True, baselines: bool = True) -> list[dict[str, Any]]:
    """The settings of ``trenchbot eval fig13``: the suite's adaptive ones, the finer grid (those of its
    points the suite does not already have), then the suite's baselines."""
    from trenchbot.evaluation.spec import load_spec

    spec, _ = load_spec(FIG13_SUITE)
    adaptive = [dict(p) for p in spec.points if p.get("slam", "adaptive") == "adaptive"]
    others = [dict(p) for p in spec.points if p.get("slam", "adaptive") != "adaptive"]
    points = list(adaptive)
    if fine:
        have = {(p.get("theta_deg"), p.get("tau_m"), p.get("k_failures")) for p in adaptive}
        points += [{"setting": f"{t:g}/{u:g}/{k}", "slam": "adaptive", "theta_deg": t, "tau_m": u, "k_failures": k}
                   for t, u, k in FIG13_FINE if (t, u, k) not in have]
    if baselines:
        points += others
    return points


def fig13_overrides(*, bag: Path | None = None, fine: bool = True, baselines: bool = True, duration: float = 160.0,
                    seed: int = 0) -> list[str]:
    """The ``trenchbot eval fig13`` options as overrides of the ``fig13`` suite."""
    if duration <= 0:
        raise ConfigError(f"--duration must be positive, got {duration}", key_path="--duration")
    sets = [f"params.bag_duration_s={float(duration)}", f"params.bag_seed={seed}",
            f"points={json.dumps(fig13_points(fine=fine, baselines=baselines))}"]
    if bag is not None:
        from trenchbot.evaluation.adapters.slam import bag_digest

        if not bag.exists():
            raise ConfigError("no such bag", source=str(bag))
        sets += [f"params.bag={json.dumps(str(bag.resolve()))}", f"params.bag_sha256={bag_digest(bag)}"]
    return sets


def run_fig13_suite(out: Path, *, bag: Path | None = None, fine: bool = True, baselines: bool = True,
                    duration: float = 160.0, seed: int = 0, workers: int | None = None,
                    quiet: bool = False) -> tuple[Any, list[dict[str, Any]] | None, Path]:
    """``trenchbot eval fig13``: the ``fig13`` suite into ``out`` (resumable), then ``fig13.csv``,
    ``fig13.json`` and ``fig13.png`` from its results. Returns the outcome, the rows (None when
    interrupted) and the bag replayed."""
    from trenchbot.evaluation.adapters.slam import rough_bag_path
    from trenchbot.evaluation.cli import run_suite

    sets = fig13_overrides(bag=bag, fine=fine, baselines=baselines, duration=duration, seed=seed)
    used_bag = bag.resolve() if bag is not None else rough_bag_path(out, float(duration), seed)
    outcome, _ = run_suite(FIG13_SUITE, out=out, workers=workers, overrides=sets, quiet=quiet)
    if outcome.interrupted:
        return outcome, None, used_bag
    rows = fig13_rows(out)
    atomic_write_text(out / "fig13.json", jsonout.dumps({"bag": str(used_bag), "rows": rows}, indent=2, default=_json_default))
    lines = [",".join(FIG13_COLUMNS)]
    lines += [",".join(_csv_cell(r[h]) for h in FIG13_COLUMNS) for r in rows]
    atomic_write_text(out / "fig13.csv", "\n".join(lines) + "\n")
    _plot_fig13(rows, out / "fig13.png")
    return outcome, rows, used_bag


def fig13_rows(sweep_dir: Path) -> list[dict[str, Any]]:
    """One row per planned setting of a ``fig13`` sweep folder (in the manifest's order); a failed or
    missing replay is a row with its error and empty figures."""
    from trenchbot.evaluation.store import ResultStore

    store = ResultStore(sweep_dir)
    rows = []
    for run in store.read_manifest()["runs"]:
        point = run["point"]
        row: dict[str, Any] = {h: None for h in FIG13_COLUMNS}
        row.update(setting=point.get("setting"), slam=point.get("slam", "adaptive"), error="")
        result = store.read_result(run["run_id"])
        if result is None:
            error = store.read_error(run["run_id"])
            row["error"] = f"{error.get('error_type')}: {error.get('message')}" if error else "not run yet"
        else:
            m = result["metrics"]
            row.update(ate_m=m.get("ground_truth.ate_m"), map_length_error=m.get("ground_truth.map_length_error"),
                       rpe_trans_m=m.get("ground_truth.rpe_trans_m"), keyframes=m.get("slam.keyframes"),
                       failures=m.get("slam.failures"), degraded_spells=m.get("slam.degraded_spells", 0),
                       wall_s=m.get("wall_time_s"))
        rows.append(row)
    return rows


def _csv_cell(value: Any) -> str:
    text = "" if value is None else str(value)
    return f'"{text.replace(chr(34), chr(34) * 2)}"' if any(c in text for c in ',"\n') else text


def _fmt(value: Any, fmt: str) -> str:
    return "-" if value is None else fmt.format(value)


def _plot_fig13(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def values(key: str, scale: float = 1.0) -> list[float]:
        return [math.nan if r[key] is None else scale * abs(float(r[key])) for r in rows]

    labels = [r["setting"] + (" (failed)" if r.get("error") else "") for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.45 * len(rows)), 7), sharex=True)
    axes[0].bar(x, values("map_length_error", 100.0), color="tab:blue")
    axes[0].set_ylabel("|map length error| (%)")
    axes[1].bar(x, values("ate_m"), color="tab:orange")
    axes[1].axhline(0.10, color="k", ls="--", lw=0.8, label="0.10 m tolerance")
    axes[1].set_ylabel("ATE (m)")
    axes[1].legend()
    axes[1].set_xticks(x, labels, rotation=70, fontsize=8)
    fig.suptitle("Figure 13: adaptive keyframe parameters (theta deg / tau m / K)")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
