"""The inspection report: ``DIR/report.html`` (self-contained, opens offline) plus PNG plots beside it.

Built from the mission record alone (:mod:`~trenchbot.plugins.inspection.record`), so a record left
by a killed run gives a partial report. The HTML has inline CSS and every image as a ``data:``
URI; no script, no font or style sheet from anywhere else. Sections (element ids): ``summary``,
``route-map``, ``readings``, ``anomalies``, ``grades``, ``navigation``, ``states``, ``frames``,
``thresholds``.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.fileio import atomic_savefig, atomic_write_text
from trenchbot.plugins.inspection.alarms import AlarmRule, summary_alarms
from trenchbot.plugins.inspection.assessment import GRADE_MEANING, compute_grades, graded_reading
from trenchbot.plugins.inspection.record import MissionRecord, read_record

LEVEL_COLOURS = {"notice": "#d4a017", "warning": "#e07000", "danger": "#c00000", None: "#555555"}
GRADE_COLOURS = {"A": "#2e8b57", "B": "#9acd32", "C": "#ff9f1a", "D": "#d62728"}
STATE_COLOURS = {
    "idle": "#999999",
    "driving": "#1f77b4",
    "at_checkpoint": "#17becf",
    "avoiding": "#9467bd",
    "alarm_hold": "#d62728",
    "returning": "#ff7f0e",
    "done": "#2ca02c",
    "aborted": "#000000",
}
PLOT_GROUPS: list[tuple[str, list[str], str]] = [
    ("O2", ["o2"], "%vol"),
    ("CH4", ["ch4"], "%LEL"),
    ("CO", ["co"], "ppm"),
    ("H2S", ["h2s"], "ppm"),
    ("Temperature", ["temperature", "ir_max"], "degC"),
    ("IR hot spot", ["ir_hotspot"], "K above ambient"),
    ("Humidity", ["humidity"], "%RH"),
    ("Water depth", ["water_depth"], "m"),
]

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#1f3b57;color:#fff;padding:14px 24px}header h1{margin:0;font-size:22px}
main{padding:8px 24px 40px;max-width:1300px}
section{background:#fff;border:1px solid #ddd;border-radius:6px;margin:16px 0;padding:12px 18px}
h2{font-size:18px;margin:4px 0 10px;color:#1f3b57}
table{border-collapse:collapse;font-size:13px}th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#eef2f6}img.fig{max-width:100%;height:auto;border:1px solid #eee}
.partial{background:#fff3cd;border:1px solid #e0b000;padding:8px 12px;border-radius:4px;margin-top:12px}
.grade{display:inline-block;min-width:22px;text-align:center;color:#fff;border-radius:3px;font-weight:bold}
.lvl-notice{color:#9a7400}.lvl-warning{color:#c05800}.lvl-danger{color:#c00000;font-weight:bold}
.frames{display:flex;flex-wrap:wrap;gap:10px}.frames figure{margin:0;font-size:12px;max-width:330px}
.frames img{max-width:320px;height:auto}.muted{color:#777}
"""


def _data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _esc(x: Any) -> str:
    return html.escape("" if x is None else str(x))


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "-"
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"
    return str(x)


def _rules(record: MissionRecord) -> dict[str, AlarmRule]:
    return record.rules()


def record_grades(record: MissionRecord) -> list[dict[str, Any]]:
    """The grades of a recorded run: the readings that count (:func:`graded_reading`) through
    :func:`compute_grades`, the code path the monitor uses for ``summary.json``."""
    rules = _rules(record)
    grading = record.grading()
    readings = [g for g in (graded_reading(r) for r in record.readings) if g is not None]
    alarm_ch = [a["chainage_m"] for a in record.alarms if a.get("change") == "raised" and a.get("chainage_m") is not None]
    return compute_grades(readings, rules=rules, config=grading, alarm_chainages=alarm_ch)


# --------------------------------------------------------------------------- figures


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_route_map(record: MissionRecord, out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 4.2), dpi=100)
    grid = record.map()
    if grid is not None:
        d = grid.data.astype(float)
        img = np.where(d < 0, 0.75, 1.0 - np.clip(d, 0, 100) / 100.0)
        x0, y0 = grid.origin.x, grid.origin.y
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", interpolation="nearest",
                  extent=(x0, x0 + grid.width * grid.resolution, y0, y0 + grid.height * grid.resolution))
    route = record.route()
    shown = route
    if route.ndim == 2 and len(route) >= 2:
        if record.poses:
            ch_max = max((p.get("chainage_m") or 0.0) for p in record.poses)
            # draw only the part of a long default route the mission used
            from trenchbot.plugins.inspection.route import Route

            r = Route(route, float(record.meta.get("route_start_chainage") or 0.0))
            c0 = r.start_chainage
            shown = r.between(c0, c0 + max(1.0, min(r.length, ch_max - c0 + 2.0)))
        ax.plot(shown[:, 0], shown[:, 1], "--", color="#888", lw=1, label="route")
    if record.poses:
        xy = np.array([[p["x"], p["y"]] for p in record.poses])
        states = [p.get("state", "driving") for p in record.poses]
        for state in dict.fromkeys(states):
            m = np.array([s == state for s in states])
            ax.scatter(xy[m, 0], xy[m, 1], s=4, color=STATE_COLOURS.get(state, "#1f77b4"), label=state)
    for a in record.alarms:
        if a.get("change") != "raised" or a.get("x") is None:
            continue
        ax.scatter([a["x"]], [a["y"]], marker="*", s=160, color=LEVEL_COLOURS.get(a.get("level")),
                   edgecolor="k", zorder=5)
        ax.annotate(f"{a['rule']} ({a['level']})", (a["x"], a["y"]), xytext=(4, 8), textcoords="offset points",
                    fontsize=8)
    extent_pts = [np.asarray(shown)] if route.ndim == 2 and len(route) >= 2 else []
    if record.poses:
        extent_pts.append(np.array([[p["x"], p["y"]] for p in record.poses]))
    if extent_pts:
        allp = np.vstack(extent_pts)
        lo, hi = allp.min(axis=0) - 1.5, allp.max(axis=0) + 1.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, map)")
    ax.set_ylabel("y (m)")
    ax.set_title("Route on the map, robot track by mission state, anomalies (stars)")
    ax.legend(loc="upper right", fontsize=7, markerscale=3)
    fig.tight_layout()
    atomic_savefig(fig, out)
    plt.close(fig)
    return out


def plot_readings(record: MissionRecord, out: Path) -> Path:
    plt = _plt()
    rules = _rules(record)
    by_q: dict[str, list[tuple[float, float, str]]] = {}
    for r in record.readings:
        if r.get("chainage_m") is None or r.get("value") is None:
            continue
        by_q.setdefault(r["quantity"], []).append((r["chainage_m"], r["value"], r.get("state", "")))
    groups = [g for g in PLOT_GROUPS if any(q in by_q for q in g[1])] or PLOT_GROUPS[:1]
    fig, axes = plt.subplots(len(groups), 1, figsize=(12, 1.9 * len(groups) + 0.6), dpi=100, sharex=True,
                             squeeze=False)
    for ax, (title, quantities, unit) in zip(axes[:, 0], groups, strict=True):
        for q in quantities:
            pts = by_q.get(q, [])
            if not pts:
                continue
            arr = np.array([(c, v) for c, v, _ in pts])
            ret = np.array([s == "returning" for _, _, s in pts])
            ax.plot(arr[~ret, 0], arr[~ret, 1], ".", ms=2, label=f"{q} outbound")
            if ret.any():
                ax.plot(arr[ret, 0], arr[ret, 1], ".", ms=2, alpha=0.6, label=f"{q} returning")
            for rule in rules.values():
                if rule.quantity.value != q:
                    continue
                for t in rule.thresholds:
                    ax.axhline(t.value, color=LEVEL_COLOURS[t.level.value], lw=0.9, ls="--")
                    ax.text(1.001, t.value, f"{t.level.value} {t.value:g}", transform=ax.get_yaxis_transform(),
                            fontsize=7, color=LEVEL_COLOURS[t.level.value], va="center")
        for a in record.alarms:
            if a.get("change") == "raised" and a.get("quantity") in quantities and a.get("chainage_m") is not None:
                ax.axvline(a["chainage_m"], color=LEVEL_COLOURS.get(a.get("level")), lw=0.8, alpha=0.7)
        ax.set_ylabel(f"{title}\n({unit})", fontsize=8)
        ax.legend(loc="upper left", fontsize=6)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("chainage (m)")
    fig.suptitle("Readings along the chainage, with alarm thresholds (dashed) and alarms (vertical lines)")
    fig.tight_layout()
    atomic_savefig(fig, out)
    plt.close(fig)
    return out


def plot_grades(grades: Sequence[dict[str, Any]], out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 2.6), dpi=100)
    for g in grades:
        ax.bar(g["start_m"], max(g["score"], 0.03), width=g["end_m"] - g["start_m"], align="edge",
               color=GRADE_COLOURS[g["grade"]], edgecolor="k", lw=0.5)
        ax.text((g["start_m"] + g["end_m"]) / 2, max(g["score"], 0.03) + 0.05, g["grade"], ha="center", fontsize=9)
    ax.set_xlabel("chainage (m)")
    ax.set_ylabel("score (0-3)")
    ax.set_ylim(0, 3.3)
    ax.set_title("Condition per segment (A good, B fair, C poor, D bad)")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, out)
    plt.close(fig)
    return out


def plot_navigation(record: MissionRecord, out: Path) -> Path:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(12, 4.8), dpi=100, sharex=True)
    if record.poses:
        t = np.array([p["t"] for p in record.poses])
        ch = np.array([p.get("chainage_m") or 0.0 for p in record.poses])
        xy = np.array([[p["x"], p["y"]] for p in record.poses])
        states = [p.get("state", "") for p in record.poses]
        for state in dict.fromkeys(states):
            m = np.array([s == state for s in states])
            a1.scatter(t[m], ch[m], s=3, color=STATE_COLOURS.get(state, "#1f77b4"), label=state)
        if len(t) > 1:
            speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.maximum(np.diff(t), 1e-9)
            a2.plot(t[1:], speed, lw=0.8)
    for s in record.states:
        a1.axvline(s["t"], color=STATE_COLOURS.get(s.get("to"), "#999"), lw=0.6, alpha=0.6)
    a1.set_ylabel("chainage (m)")
    a1.legend(loc="upper left", fontsize=7, markerscale=3)
    a1.set_title("Mission progress: chainage over time by state (vertical lines: transitions)")
    a2.set_ylabel("speed (m/s)")
    a2.set_xlabel("time (s)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, out)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------- html


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], *, raw: bool = False) -> str:
    head = "".join(f"<th>{_esc(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c if raw else _esc(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _run_summary(folder: Path, record: MissionRecord) -> dict[str, Any]:
    return record.run_summary(folder)


def write_report(folder: str | Path, *, out: str | Path | None = None, max_frames: int = 24,
                 record: MissionRecord | None = None) -> Path:
    """Render ``folder/report.html`` (or ``out``) and its PNGs from the record in ``folder`` (or ``record``,
    read from it already). What the record could not supply is listed in the summary section and left in
    ``record.warnings``."""
    folder = Path(folder)
    record = record if record is not None else read_record(folder)
    out_path = Path(out) if out is not None else folder / "report.html"
    fig_dir = out_path.parent / "report"
    fig_dir.mkdir(parents=True, exist_ok=True)
    grades = record_grades(record)
    figs = {
        "route": plot_route_map(record, fig_dir / "route_map.png"),
        "readings": plot_readings(record, fig_dir / "readings.png"),
        "grades": plot_grades(grades, fig_dir / "grades.png"),
        "navigation": plot_navigation(record, fig_dir / "navigation.png"),
    }
    summary = _run_summary(folder, record)
    nav = summary.get("navigation", {}) if isinstance(summary.get("navigation"), dict) else {}
    alarms = summary_alarms(record.alarms)
    raised = [a for a in record.alarms if a.get("change") == "raised"]
    final_state = record.states[-1]["to"] if record.states else (record.end or {}).get("mission_state", "-")
    parts: list[str] = []
    title = f"Inspection report: {_esc(record.meta.get('profile', ''))}"
    banner = ""
    if not record.complete:
        banner = (
            f"<div class='partial'><b>Partial report.</b> The record has no end line: the run was stopped "
            f"before it finished. It covers the mission up to t = {record.last_time:.1f} s"
            f"{' (its last line was torn and dropped)' if record.torn_last_line else ''}.</div>"
        )
    max_ch = max((p.get("chainage_m") or 0.0 for p in record.poses), default=0.0)
    worst = max((g["grade"] for g in grades), default="-")
    rows = [
        ("status", "complete" if record.complete else "partial (interrupted)"),
        ("run status", summary.get("status", "-")),
        ("final mission state", final_state),
        ("duration (s)", _fmt(record.last_time, 4)),
        ("furthest chainage (m)", _fmt(max_ch, 4)),
        ("readings", str(len(record.readings))),
        ("alarms raised", str(len(raised))),
        ("segments graded", str(len(grades))),
        ("worst grade", worst),
        ("frames captured", str(len(record.frames))),
    ]
    mission = summary.get("mission") if isinstance(summary.get("mission"), dict) else {}
    for block in mission.get("blocked") or []:
        rows.append(("blocked", f"{block.get('message')} (t = {_fmt(block.get('t'), 4)} s, {block.get('action')})"))
    if record.bad_lines:
        rows.append(("unreadable record lines", ", ".join(map(str, record.bad_lines[:20]))))

    def summary_section() -> str:
        problems = record.problems()
        damage = ""
        if problems:
            damage = ("<div class='partial'><b>Damaged record.</b> What could not be read was skipped:<ul>"
                      + "".join(f"<li>{_esc(p)}</li>" for p in problems) + "</ul></div>")
        return f"<section id='summary'><h2>Summary</h2>{banner}{damage}{_table(['item', 'value'], rows)}</section>"

    parts.append(summary_section())
    parts.append(
        f"<section id='route-map'><h2>Route on the map</h2><img class='fig' alt='route map' "
        f"src='{_data_uri(figs['route'])}'></section>"
    )
    parts.append(
        f"<section id='readings'><h2>Readings along the chainage</h2><img class='fig' alt='readings' "
        f"src='{_data_uri(figs['readings'])}'></section>"
    )
    anomaly_rows = [
        [
            f"{a['time_s']:.1f}",
            _fmt(a.get("chainage_m"), 4),
            _esc(a["rule"]),
            f"<span class='lvl-{_esc(a['level'])}'>{_esc(a['level'])}</span>",
            f"{_fmt(a['value'])} {_esc(a.get('unit', ''))}",
            _esc(a["action"]),
            f"({_fmt(r.get('x'))}, {_fmt(r.get('y'))})",
        ]
        for a, r in zip(alarms, raised, strict=True)
    ]
    parts.append(
        "<section id='anomalies'><h2>Anomalies</h2>"
        + (
            _table(["time (s)", "chainage (m)", "rule", "level", "value", "action", "map x, y (m)"], anomaly_rows,
                   raw=True)
            if anomaly_rows
            else "<p class='muted'>No alarm was raised.</p>"
        )
        + "</section>"
    )
    grade_rows = [
        [
            f"{g['start_m']:g}-{g['end_m']:g}",
            f"<span class='grade' style='background:{GRADE_COLOURS[g['grade']]}'>{g['grade']}</span> "
            f"{GRADE_MEANING[g['grade']]}",
            f"{g['score']:.2f}",
            *[_fmt(g["groups"].get(k)) for k in ("air", "thermal", "humidity", "water")],
            _esc(g["worst_level"] or "-"),
            str(g["alarms"]),
            str(g["readings"]),
        ]
        for g in grades
    ]
    parts.append(
        f"<section id='grades'><h2>Condition per segment</h2><img class='fig' alt='grades' "
        f"src='{_data_uri(figs['grades'])}'>"
        + _table(["chainage (m)", "grade", "score", "air", "thermal", "humidity", "water", "worst level", "alarms",
                  "readings"], grade_rows, raw=True)
        + "<p class='muted'>Severity 0-3 per group (worst rule in the group); score = weighted mean; "
        "weights and bounds in docs/inspection.md.</p></section>"
    )
    nav_rows = [(k, _fmt(v, 4)) for k, v in nav.items() if isinstance(v, int | float | str | bool)]
    for key in ("success", "time_s", "path_length_m", "collisions", "min_clearance_m", "local_planner_calls",
                "replans"):
        if key in summary and key not in nav and not isinstance(summary[key], dict | list):
            nav_rows.append((key, _fmt(summary[key], 4)))
    tracking = summary.get("tracking_error_m")
    if isinstance(tracking, dict):
        nav_rows += [(f"tracking_error_m {k}", _fmt(v, 4)) for k, v in tracking.items()]
    parts.append(
        f"<section id='navigation'><h2>Navigation</h2><img class='fig' alt='navigation' "
        f"src='{_data_uri(figs['navigation'])}'>"
        + (_table(["figure", "value"], nav_rows) if nav_rows else "<p class='muted'>No navigation figures.</p>")
        + "</section>"
    )
    state_rows = [
        [f"{s['t']:.1f}", _esc(s.get("from")), _esc(s.get("to")), _fmt(s.get("chainage_m"), 4), _esc(s.get("reason"))]
        for s in record.states
    ]
    parts.append(
        "<section id='states'><h2>Mission state transitions</h2>"
        + (_table(["time (s)", "from", "to", "chainage (m)", "reason"], state_rows, raw=True) if state_rows
           else "<p class='muted'>No state transitions recorded.</p>")
        + "</section>"
    )
    frames = sorted(record.frames, key=lambda f: (f.get("label") == "periodic", f["t"]))[:max_frames]
    figures = []
    for f in sorted(frames, key=lambda f: f["t"]):
        path = record.frame_path(f)
        if path is None:
            continue
        caption = f"{_esc(f['kind'])} t={f['t']:.1f} s, chainage {_fmt(f.get('chainage_m'), 4)} m, {_esc(f.get('label'))}"
        if f.get("max_c") is not None:
            caption += f", max {f['max_c']:.1f} degC"
        figures.append(f"<figure><img alt='{_esc(f['kind'])} frame' src='{_data_uri(path)}'><figcaption>{caption}"
                       "</figcaption></figure>")
    parts.append(
        "<section id='frames'><h2>Captured frames</h2>"
        + (f"<div class='frames'>{''.join(figures)}</div>" if figures else "<p class='muted'>No frames.</p>")
        + "</section>"
    )
    th_rows = [
        [name, r.quantity.value, r.direction, t.level.value, f"{t.value:g}", f"{t.clear:g}", t.action.value,
         t.confidence, t.source]
        for name, r in _rules(record).items()
        for t in r.thresholds
    ]
    parts.append(
        "<section id='thresholds'><h2>Alarm thresholds used</h2>"
        + _table(["rule", "quantity", "direction", "level", "set", "clear", "action", "conf.", "source"], th_rows)
        + "<p class='muted'>Confidence: C checked in a stored copy of the source, S secondary source, U assumption."
        "</p></section>"
    )
    parts[0] = summary_section()  # with the problems found while the sections were built (frames, rules)
    doc = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{title}</title><style>{CSS}</style></head><body>"
        f"<header><h1>{title}</h1><div>trenchbot inspection mission record {_esc(str(record.folder))}</div></header>"
        f"<main>{''.join(parts)}</main></body></html>"
    )
    atomic_write_text(out_path, doc)
    return out_path


def register_commands(app: Any) -> None:
    import typer

    @app.command("report")
    def report_cmd(
        folder: Path = typer.Argument(..., help="A run's output folder (with inspection/record.jsonl)."),  # noqa: B008
        out: Path | None = typer.Option(None, "--out", "-o", help="HTML file (default: FOLDER/report.html)."),  # noqa: B008
    ) -> None:
        """Turn an inspection mission record (also a partial one, from a killed run) into FOLDER/report.html.

        Exit status 0 when a report was written, also from a damaged record (each problem is printed as a
        warning naming the file and line, and listed in the report); 2 when the record is unusable
        (missing, empty, no readable line, not a mission record)."""
        from trenchbot.core.errors import ConfigError
        from trenchbot.plugins.observers.rerun_serving import repair_report

        if not folder.is_dir():
            raise ConfigError(f"{folder}: no such folder")
        record = read_record(folder)
        path = write_report(folder, out=out, record=record)
        for line in repair_report(folder):  # a killed run's .rrd has no footer: rewrite it (rerun_serving)
            typer.echo(line)
        for problem in record.problems():
            typer.echo(f"warning: {problem}", err=True)
        state = "complete" if record.complete else "partial (the run did not finish)"
        typer.echo(f"report: {path} ({state}; {len(record.readings)} readings, "
                   f"{sum(a.get('change') == 'raised' for a in record.alarms)} alarms)")
