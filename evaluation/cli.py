"""``trenchbot eval run|report|suites``: run a sweep spec on an engine, aggregate a sweep folder."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from trenchbot.core.errors import ConfigError
from trenchbot.evaluation.engines import ENGINES, make_engine
from trenchbot.evaluation.progress import SweepProgress
from trenchbot.evaluation.runner import Sweep, SweepOutcome
from trenchbot.evaluation.spec import SUITES_DIR, load_spec, read_spec_mapping, suite_names

DEFAULT_OUT = Path("runs") / "eval"


def run_suite(
    spec_ref: str | Path,
    *,
    out: Path | None = None,
    workers: int | None = None,
    engine: str = "local",
    address: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    log_every: int | None = None,
    quiet: bool = False,
    retry_failed: bool = True,
    report: bool = True,
) -> tuple[SweepOutcome, Path | None]:
    """Run a spec (a path or ``suite:NAME``) and write its report; what the shortcut commands call.

    Returns the outcome and the report folder (None when no report was written).
    """
    from trenchbot.evaluation.report import write_report

    spec, path = load_spec(spec_ref, list(overrides))
    out_dir = out or DEFAULT_OUT / spec.suite
    sweep = Sweep(spec, path, out_dir)
    eng = make_engine(engine, workers=workers, address=address)
    progress = SweepProgress(f"eval {spec.suite}", log_every=log_every, quiet=quiet)
    previous = signal.getsignal(signal.SIGTERM)

    def _term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _term)
    except ValueError:  # not the main thread
        previous = None
    try:
        outcome = sweep.run(eng, progress=progress, retry_failed=retry_failed)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    report_dir = None
    if report and not outcome.interrupted:
        _, report_dir = write_report(out_dir)
    return outcome, report_dir


def echo_outcome(outcome: SweepOutcome, report_dir: Path | None, *, show_out_dir: bool = False) -> None:
    """A sweep's outcome on stderr, as ``trenchbot eval run`` and the shortcut commands print it.

    One line with the runs planned, already done, finished and failed, the wall time and the engine
    (with ``show_out_dir``, also the sweep folder); then the report's path when ``report_dir`` is
    given, and how to resume when the sweep was interrupted.
    """
    where = (f"on {outcome.engine['engine']} (capacity {outcome.engine.get('capacity')})" if outcome.engine
             else "(nothing to run)")
    typer.echo(f"{outcome.planned} runs planned: {outcome.skipped} already done, {outcome.succeeded} finished, "
               f"{outcome.failed} failed, wall time {outcome.wall_s:.1f} s {where}"
               + (f"; sweep in {outcome.out_dir}" if show_out_dir else ""), err=True)
    if report_dir is not None:
        typer.echo(f"report: {report_dir / 'summary.md'}", err=True)
    if outcome.interrupted:
        typer.echo(f"interrupted: {outcome.remaining} runs left; run the same command again to resume", err=True)


def register_commands(app: typer.Typer) -> None:
    from trenchbot.core.cli import subgroup

    grp = subgroup(app, "eval", "Experiments and benchmarks")

    @grp.command("run")
    def run_cmd(
        spec: Annotated[str, typer.Argument(help="Sweep spec: a YAML path or suite:NAME (see `trenchbot eval suites`).")],
        out: Annotated[Path | None, typer.Option("--out", "-o", help="Output folder (default runs/eval/SUITE).")] = None,
        workers: Annotated[int | None, typer.Option("--workers", "-j", help="Runs in parallel (default: CPUs).")] = None,
        engine: Annotated[str, typer.Option("--engine", "-e", help=f"One of {', '.join(ENGINES)}.")] = "local",
        address: Annotated[str | None, typer.Option("--address", help="Ray or Dask cluster address.")] = None,
        overrides: Annotated[list[str] | None, typer.Option("--set", "-s", metavar="KEY=VALUE",
                                                            help="Override a spec key, e.g. seeds.count=2.")] = None,
        log_every: Annotated[int | None, typer.Option(help="Without a terminal: a log line every N runs.")] = None,
        retry_failed: Annotated[bool, typer.Option("--retry-failed/--skip-failed",
                                                   help="Re-run runs that left an error record.")] = True,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Only list the planned runs and their state.")] = False,
        no_report: Annotated[bool, typer.Option("--no-report", help="Do not write the report afterwards.")] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    ) -> None:
        """Run every planned run of a sweep that has no result yet; skip the others (resume).

        Results land in OUT/results, a report in OUT/report. Exit status 1 when a run failed
        (its error record is retried next time), 130 when interrupted (re-run to resume).
        """
        if engine not in ENGINES:
            raise ConfigError(f"unknown engine {engine!r} (engines: {', '.join(ENGINES)})", key_path="--engine")
        if dry_run:
            spec_obj, path = load_spec(spec, list(overrides or []))
            sweep = Sweep(spec_obj, path, out or DEFAULT_OUT / spec_obj.suite)
            state = sweep.status()
            done = {r.run_id for r in state["done"]}
            failed = {r.run_id for r in state["failed"]}
            for run in sweep.runs:
                mark = "done" if run.run_id in done else "failed" if run.run_id in failed else "todo"
                point = " ".join(f"{k}={v}" for k, v in run.point.items())
                typer.echo(f"{run.run_id[:12]}  {mark:6}  {point} seed={run.seed}")
            typer.echo(f"{len(sweep.runs)} runs: {len(state['done'])} done, {len(state['failed'])} failed, "
                       f"{len(state['missing'])} not run")
            return
        outcome, report_dir = run_suite(spec, out=out, workers=workers, engine=engine, address=address,
                                        overrides=list(overrides or []), log_every=log_every, quiet=quiet,
                                        retry_failed=retry_failed, report=not no_report)
        echo_outcome(outcome, report_dir)
        if outcome.interrupted:
            raise typer.Exit(130)
        if outcome.failed:
            raise typer.Exit(1)

    @grp.command("report")
    def report_cmd(
        sweep_dir: Annotated[Path, typer.Argument(help="A sweep output folder (with sweep.json).")],
        out: Annotated[Path | None, typer.Option("--out", "-o", help="Report folder (default SWEEP_DIR/report).")] = None,
        plots: Annotated[bool, typer.Option("--plots/--no-plots")] = True,
    ) -> None:
        """Aggregate a sweep: summary.csv, summary.md (Markdown tables) and plots/<metric>.png."""
        from trenchbot.evaluation.report import write_report

        report, target = write_report(sweep_dir, out, plots=plots)
        sys.stdout.write((target / "summary.md").read_text(encoding="utf-8"))
        typer.echo(f"wrote {target / 'summary.csv'}, {target / 'summary.md'} and {len(report.metrics) if plots else 0} "
                   f"plots; sweep wall time {report.wall_s:.1f} s over {report.sessions} invocation(s)"
                   + (f" ({report.unfinished_sessions} killed, their time not counted)"
                      if report.unfinished_sessions else "")
                   + f", compute {report.compute_s:.1f} s (sum of run wall times)", err=True)

    @grp.command("suites")
    def suites_cmd() -> None:
        """List the shipped suites (run them as suite:NAME)."""
        for name in suite_names():
            try:
                data = read_spec_mapping(SUITES_DIR / f"{name}.yaml")
                desc = str(data.get("description", "")).strip().splitlines()[0] if data.get("description") else ""
            except ConfigError as exc:
                desc = f"(unreadable: {exc})"
            typer.echo(f"{name:20} {desc}")
