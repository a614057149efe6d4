"""The ``trenchbot`` command line.

Core commands live here; plugin packages add theirs through the ``trenchbot_register_commands``
hook (``world``, ``sim``, ``plan``, ``slam``, ``probe``, ``eval`` ...). Every error trenchbot
raises on purpose becomes one line on stderr and its exit status (2 for bad input), never a
traceback.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer
import yaml
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from trenchbot import __version__
from trenchbot.core import jsonout
from trenchbot.core.errors import TrenchbotError
from trenchbot.core.fileio import output_size_line
from trenchbot.core.profile import (
    available_profiles,
    empty_profile_reason,
    load_profile,
    read_yaml,
    require_runnable,
)
from trenchbot.core.registry import PluginRegistry, default_registry

console = Console()
err_console = Console(stderr=True)

SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        "-s",
        help="Override a profile key: key.path=value (YAML value; numeric parts index lists). Repeatable.",
        metavar="KEY=VALUE",
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Machine-readable JSON on stdout.")]


def subgroup(app: typer.Typer, name: str, help: str) -> typer.Typer:
    """The sub-command group ``name`` of ``app`` (``eval``, ``world``, ``sim``...), created on first use.

    Lets several plugin packages add commands to one group: ``subgroup(app, "eval", ...).command("table1")``.
    """
    for group in app.registered_groups:
        if group.name == name and group.typer_instance is not None:
            return group.typer_instance
    child = typer.Typer(name=name, help=help, no_args_is_help=True, add_completion=False)
    app.add_typer(child, name=name)
    return child


def _version(value: bool) -> None:
    if value:
        console.print(f"trenchbot {__version__}")
        raise typer.Exit()


def build_app(registry: PluginRegistry | None = None) -> typer.Typer:
    """The CLI with the core commands and every plugin's commands."""
    app = typer.Typer(
        name="trenchbot",
        help="Autonomous inspection robots for underground cable trenches: run profiles, "
        "inspect plugins, simulate, plan, map and evaluate.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )

    @app.callback()
    def _root(
        version: Annotated[
            bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
        ] = False,
    ) -> None:
        """trenchbot: plugin-based robotics framework for cable-trench inspection."""

    def reg() -> PluginRegistry:
        return registry or default_registry()

    @app.command("plugins")
    def plugins_cmd(as_json: JsonOption = False) -> None:
        """List every registered plugin: kind, name, distribution, module, summary.

        Packages that failed to load are reported on stderr; the others are still listed.
        """
        r = reg()
        entries = r.entries()
        if as_json:
            typer.echo(jsonout.dumps([e.as_json() for e in entries], indent=2))
        else:
            table = Table(title="trenchbot plugins")
            for column in ("kind", "name", "distribution"):
                table.add_column(column, no_wrap=True)
            table.add_column("module", overflow="fold")
            table.add_column("summary", ratio=1)
            for e in entries:
                table.add_row(e.kind.value, e.name, e.distribution, e.module, e.summary)
            console.print(table)
        for problem in r.problems:
            err_console.print(f"[yellow]warning:[/] {problem.distribution} ({problem.module}): {problem.message}")

    @app.command("profiles")
    def profiles_cmd(as_json: JsonOption = False) -> None:
        """List the profiles on the search path ($TRENCHBOT_PROFILE_PATH, then the built-in ones)."""
        rows = []
        for name, path in available_profiles().items():
            try:
                description = str(read_yaml(path).get("description", ""))
            except TrenchbotError as exc:
                description = f"(unreadable: {exc})"
            rows.append({"name": name, "path": str(path), "description": description})
        if as_json:
            typer.echo(jsonout.dumps(rows, indent=2))
            return
        table = Table(title="trenchbot profiles")
        for column in ("name", "description", "path"):
            table.add_column(column)
        for row in rows:
            table.add_row(row["name"], row["description"], row["path"])
        console.print(table)

    @app.command("check")
    def check_cmd(
        profile: Annotated[str, typer.Argument(help="Profile name or path to a YAML file.")],
        overrides: SetOption = None,
        as_json: JsonOption = False,
    ) -> None:
        """Validate a profile and print it resolved (extends merged, overrides applied, defaults filled).

        Exit status 2 when the profile is invalid, with the file, key path and allowed values.
        """
        loaded = load_profile(profile, overrides or [], registry=reg())
        empty = empty_profile_reason(loaded)
        if empty is not None:
            err_console.print(f"[yellow]warning (empty profile):[/] {empty}; `trenchbot run` refuses it")
        resolved = loaded.resolved_dict()
        if as_json:
            typer.echo(jsonout.dumps(resolved, indent=2))
        else:
            typer.echo(yaml.safe_dump(resolved, sort_keys=False), nl=False)

    @app.command("run")
    def run_cmd(
        profile: Annotated[str, typer.Argument(help="Profile name or path (default: the bench profile).")] = "bench",
        overrides: SetOption = None,
        out: Annotated[
            Path | None, typer.Option("--out", "-o", help="Output folder (default: runs/PROFILE-TIMESTAMP).")
        ] = None,
        duration: Annotated[float | None, typer.Option(help="Override mission.duration_s (s).")] = None,
        seed: Annotated[int | None, typer.Option(help="Override the profile's seed.")] = None,
        world: Annotated[
            str | None, typer.Option(help="World file or built-in world name (profiles with a 'world' shortcut).")
        ] = None,
        fusion: Annotated[
            str | None, typer.Option(help="Global/local fusion policy (profiles with a 'fusion' shortcut).")
        ] = None,
        record: Annotated[
            bool, typer.Option("--record", help="Write a rerun recording (profiles with a 'record' shortcut).")
        ] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ) -> None:
        """Run a profile: bring up its plugins, run the mission, shut down cleanly.

        Writes the resolved profile (profile.yaml) and the run summary (summary.json) to the output
        folder. Ctrl-C stops the motors first, then closes everything.
        """
        from trenchbot.core.runtime import Runtime

        sets = list(overrides or [])
        if seed is not None:
            sets.append(f"seed={seed}")
        if duration is not None:
            sets.append(f"mission.duration_s={duration}")
        shortcuts = {"world": world, "fusion": fusion, "record": True if record else None}
        prof = load_profile(profile, sets, registry=reg(), shortcuts=shortcuts)
        require_runnable(prof, source=profile)
        out_dir = out or Path("runs") / f"{prof.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        runtime = Runtime(prof, registry=reg(), output_dir=out_dir)
        # SIGTERM (a service manager, `kill`) ends the run like Ctrl-C: motors first, then everything.
        # Ctrl-C only sets a flag that the loop reads after the current tick (an exception raised at
        # any bytecode could land inside a lock of the observer thread's queue); a second Ctrl-C
        # raises KeyboardInterrupt at once, for a loop that is stuck.

        presses = 0

        def on_sigint(_signum: int, _frame: Any) -> None:
            nonlocal presses
            presses += 1
            if presses > 1:
                raise KeyboardInterrupt
            runtime.request_stop(interrupted=True)

        previous = signal.signal(signal.SIGTERM, lambda *_: runtime.request_stop())
        previous_int = signal.signal(signal.SIGINT, on_sigint)
        show_bar = not quiet and sys.stderr.isatty()
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
            TimeElapsedColumn(),
            console=err_console,
            disable=not show_bar,
        ) as bar:
            task = bar.add_task(f"run {prof.name}", total=prof.mission.duration_s)

            def progress(elapsed: float, total: float) -> None:
                bar.update(task, completed=elapsed, total=total)

            try:
                summary = runtime.run(progress=progress)
            finally:
                signal.signal(signal.SIGTERM, previous)
                signal.signal(signal.SIGINT, previous_int)
        _print_summary(summary.as_dict(), out_dir)
        console.print(output_size_line(out_dir), highlight=False)
        if summary.status == "error":
            raise typer.Exit(1)
        if summary.status == "interrupted":
            raise typer.Exit(130)

    reg().hook.trenchbot_register_commands(app=app)
    return app


def _print_summary(summary: dict[str, Any], out_dir: Path) -> None:
    table = Table(title=f"run {summary['status']}", show_header=False)
    table.add_column("key")
    table.add_column("value")
    for key in ("status", "error", "sim_time_s", "wall_time_s", "ticks"):
        value = summary.get(key)
        if value is not None:
            table.add_row(key, f"{value:.2f}" if isinstance(value, float) else str(value))
    for source, count in summary.get("messages", {}).items():
        table.add_row(f"messages from {source}", str(count))
    for problem in summary.get("shutdown_errors", []) + summary.get("observer_errors", []):
        table.add_row("problem", problem)
    table.add_row("output", str(out_dir))
    console.print(table)


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns the exit status."""
    try:
        app = build_app()
        result = app(args=argv, prog_name="trenchbot", standalone_mode=False)
    except TrenchbotError as exc:
        err_console.print(f"[red]error:[/] {exc}", highlight=False, soft_wrap=True)
        return exc.exit_code
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted")
        return 130
    except KeyboardInterrupt:
        err_console.print("interrupted")
        return 130
    except typer.TyperException as exc:  # usage errors (typer's own click): show them as click would
        show = getattr(exc, "show", None)
        if callable(show):
            show()
        else:
            err_console.print(f"error: {exc}")
        code = getattr(exc, "exit_code", 2)
        return code if isinstance(code, int) else 2
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
