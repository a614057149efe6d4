"""Aggregate a sweep folder into summary.csv, a Markdown report and one PNG plot per metric.

A pure function of the folder's manifest and result files: the same results give byte-identical
``summary.csv`` and ``summary.md`` whatever engine, order or number of invocations produced them.

Runs are grouped by the report's ``rows`` axes and its ``method`` axes (the quantities compared side
by side); all other axes and the seeds are pooled. Per group and metric: n, mean, standard deviation
(ddof 1), median, min, max and the 95 % confidence interval of the mean (Student t, n - 1 degrees of
freedom). Every table states the runs planned, finished, failed and missing and the number of seeds;
failed runs are listed, never silently dropped.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from trenchbot.core.fileio import atomic_savefig
from trenchbot.evaluation.plan import _value_label
from trenchbot.evaluation.spec import Metric, SweepSpec
from trenchbot.evaluation.store import ResultStore, atomic_write_text


@dataclass
class Stats:
    n: int
    mean: float
    std: float
    median: float
    ci_low: float
    ci_high: float
    minimum: float
    maximum: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Stats:
        nan = float("nan")
        n = len(values)
        if n == 0:
            return cls(0, nan, nan, nan, nan, nan, nan, nan)
        arr = np.asarray(values, dtype=float)
        mean = float(arr.mean())
        if n > 1:
            from scipy.stats import t

            std = float(arr.std(ddof=1))
            half = float(t.ppf(0.975, n - 1)) * std / math.sqrt(n)
        else:
            std = half = nan
        return cls(n, mean, std, float(np.median(arr)), mean - half, mean + half, float(arr.min()), float(arr.max()))


@dataclass
class Group:
    rows: tuple[str, ...]
    method: str
    planned: list[dict[str, Any]] = field(default_factory=list)
    results: list[dict[str, Any]] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)

    @property
    def seeds(self) -> int:
        return len({entry["seed"] for entry in self.planned})

    @property
    def missing(self) -> int:
        return len(self.planned) - len(self.results) - len(self.errors)

    def values(self, metric: str) -> list[float]:
        out = []
        for result in self.results:
            value = result["metrics"].get(metric)
            if isinstance(value, bool):
                value = float(value)
            if isinstance(value, (int, float)) and math.isfinite(value):
                out.append(float(value))
        return out


@dataclass
class SweepReport:
    spec: SweepSpec
    row_axes: list[str]
    method_axes: list[str]
    groups: list[Group]
    metrics: list[Metric]
    stats: dict[tuple[int, str], Stats]
    paper: dict[tuple[int, str], float]
    wall_s: float
    compute_s: float
    sessions: int
    unfinished_sessions: int = 0  # invocations killed before they could record their end (kill -9)

    @property
    def planned(self) -> int:
        return sum(len(g.planned) for g in self.groups)

    @property
    def finished(self) -> int:
        return sum(len(g.results) for g in self.groups)

    @property
    def failed(self) -> int:
        return sum(len(g.errors) for g in self.groups)

    @property
    def seeds(self) -> int:
        return len(self.spec.seed_list)


def _fmt(value: float, digits: int = 4) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}" if abs(value) >= 1 else f"{value:.{digits - 1}f}"


def build_report(out_dir: Path) -> SweepReport:
    store = ResultStore(out_dir)
    manifest = store.read_manifest()
    spec = SweepSpec.model_validate(manifest["spec"])
    axes: list[str] = manifest.get("axes") or spec.axis_names()
    row_axes = list(spec.report.rows)
    method_axes = spec.report.method_axes or [a for a in axes if a not in row_axes]
    groups: dict[tuple[tuple[str, ...], str], Group] = {}
    compute_s = 0.0
    metric_names: list[str] = [m.name for m in spec.metrics]
    for entry in manifest["runs"]:
        point = entry["point"]
        rows = tuple(point.get(a, "") for a in row_axes)
        method = " ".join(f"{a}={point[a]}" if len(method_axes) > 1 else str(point[a]) for a in method_axes if a in point)
        group = groups.setdefault((rows, method or "all"), Group(rows, method or "all"))
        group.planned.append(entry)
        result = store.read_result(entry["run_id"])
        if result is not None:
            group.results.append(result)
            meta = store.read_meta(entry["run_id"]) or {}
            compute_s += float(meta.get("wall_s") or 0.0)
            if not spec.metrics:
                for key, value in result["metrics"].items():
                    if isinstance(value, (int, float)) and key not in metric_names:
                        metric_names.append(key)
            continue
        error = store.read_error(entry["run_id"])
        if error is not None:
            group.errors.append(error)
    metrics = list(spec.metrics) or [Metric(name=n) for n in sorted(metric_names)]
    row_order = list(dict.fromkeys(g.rows for g in groups.values()))
    method_order = list(dict.fromkeys(g.method for g in groups.values()))
    group_list = sorted(groups.values(), key=lambda g: (row_order.index(g.rows), method_order.index(g.method)))
    stats = {(i, m.name): Stats.of(g.values(m.name)) for i, g in enumerate(group_list) for m in metrics}
    paper: dict[tuple[int, str], float] = {}
    labels_of = {a: i for i, a in enumerate(row_axes)}
    for ref in spec.paper:
        for i, g in enumerate(group_list):
            if _matches(ref.where, g, labels_of, method_axes):
                for metric, value in ref.values.items():
                    paper[(i, metric)] = float(value)
    records = list(store.sessions())
    ended = [r for r in records if r.get("event", "end") == "end"]
    started = {r["session"] for r in records if r.get("event") == "start"}
    unfinished = len(started - {r.get("session") for r in ended})
    wall_s = sum(float(r.get("wall_s") or 0.0) for r in ended)
    return SweepReport(spec, row_axes, method_axes, group_list, metrics, stats, paper, wall_s, compute_s,
                       len(ended) + unfinished, unfinished)


def _matches(where: dict[str, Any], group: Group, row_index: dict[str, int], method_axes: list[str]) -> bool:
    if not where:
        return False
    for axis, value in where.items():
        label = _value_label(value)
        if axis in row_index:
            if group.rows[row_index[axis]] != label:
                return False
        elif axis in method_axes:
            point = group.planned[0]["point"]
            if point.get(axis) != label:
                return False
        else:
            return False  # pooled over that axis: the paper's number does not describe this group
    return True


# --------------------------------------------------------------------------- outputs


def _axis_title(report: SweepReport, axis: str) -> str:
    spec_axis = report.spec.axes.get(axis)
    return spec_axis.label if spec_axis is not None and spec_axis.label else axis


def summary_csv(report: SweepReport) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*report.row_axes, "method", "metric", "n", "mean", "std", "median", "ci95_low", "ci95_high",
                     "min", "max", "runs_planned", "runs_finished", "runs_failed", "runs_missing", "seeds", "paper"])
    for i, g in enumerate(report.groups):
        for m in report.metrics:
            s = report.stats[(i, m.name)]
            paper = report.paper.get((i, m.name))
            writer.writerow([*g.rows, g.method, m.name, s.n, *(_csv_num(v) for v in (
                s.mean, s.std, s.median, s.ci_low, s.ci_high, s.minimum, s.maximum)),
                len(g.planned), len(g.results), len(g.errors), g.missing, g.seeds,
                "" if paper is None else _csv_num(paper)])
    return buf.getvalue()


def _csv_num(value: float) -> str:
    return "" if value is None or not math.isfinite(value) else repr(round(value, 12))


def summary_markdown(report: SweepReport, plot_names: dict[str, str] | None = None) -> str:
    spec = report.spec
    lines = [f"# Suite `{spec.suite}`", ""]
    if spec.description:
        lines += [spec.description.strip(), ""]
    lines += [
        f"- runs planned: **{report.planned}**, finished: **{report.finished}**, failed: **{report.failed}**, "
        f"missing: **{report.planned - report.finished - report.failed}**",
        f"- seeds per configuration: **{report.seeds}** ({', '.join(map(str, spec.seed_list))})",
        f"- task: `{spec.task}`" + (f", base profile `{spec.profile}`" if spec.profile else ""),
        "- statistics per group over every finished run (seeds and pooled axes): mean, std (ddof 1), median, "
        "95 % confidence interval of the mean (Student t)",
    ]
    sources = sorted({ref.source for ref in spec.paper if ref.source})
    if sources:
        lines.append(f"- reference numbers (column 'paper'): {'; '.join(sources)}")
    lines += [
        "",
        "## Runs per group",
        "",
    ]
    rows_head = [_axis_title(report, a) for a in report.row_axes]
    head = [*rows_head, "method", "planned", "finished", "failed", "missing", "seeds"]
    lines += _md_table(head, [[*g.rows, g.method, str(len(g.planned)), str(len(g.results)), str(len(g.errors)),
                                str(g.missing), str(g.seeds)] for g in report.groups])
    for m in report.metrics:
        better = {"lower": ", lower is better", "higher": ", higher is better"}.get(m.better, "")
        lines += ["", f"## {m.title}{better}", ""]
        has_paper = any((i, m.name) in report.paper for i in range(len(report.groups)))
        head = [*rows_head, "method", "n", "mean", "std", "median", "95 % CI"]
        if has_paper:
            head += ["paper", "ours / paper - 1"]
        rows = []
        for i, g in enumerate(report.groups):
            s = report.stats[(i, m.name)]
            row = [*g.rows, g.method, str(s.n), _fmt(s.mean), _fmt(s.std), _fmt(s.median),
                   f"[{_fmt(s.ci_low)}, {_fmt(s.ci_high)}]" if math.isfinite(s.ci_low) else "-"]
            if has_paper:
                paper = report.paper.get((i, m.name))
                if paper is None:
                    row += ["", ""]
                else:
                    rel = s.mean / paper - 1 if paper and math.isfinite(s.mean) else float("nan")
                    row += [_fmt(paper), f"{rel * 100:+.1f} %" if math.isfinite(rel) else "-"]
            rows.append(row)
        lines += _md_table(head, rows)
        if plot_names and m.name in plot_names:
            lines += ["", f"![{m.name}]({plot_names[m.name]})"]
    failures = [(g, e) for g in report.groups for e in g.errors]
    lines += ["", f"## Failed runs ({len(failures)})", ""]
    if failures:
        lines += _md_table(["point", "seed", "error", "message"], [
            [" ".join(f"{k}={v}" for k, v in e.get("point", {}).items()), str(e.get("seed")),
             str(e.get("error_type")), str(e.get("message", "")).splitlines()[0][:160] if e.get("message") else ""]
            for _, e in failures[:100]])
        if len(failures) > 100:
            lines.append(f"\n... and {len(failures) - 100} more (see results/*/*.error.json)")
    else:
        lines.append("none")
    lines.append("")
    return "\n".join(lines)


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    def esc(cell: str) -> str:
        return cell.replace("|", "\\|")

    out = ["| " + " | ".join(map(esc, head)) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(map(esc, row)) + " |" for row in rows]
    return out


def plot_metric(report: SweepReport, metric: Metric, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    row_keys = list(dict.fromkeys(g.rows for g in report.groups))
    methods = list(dict.fromkeys(g.method for g in report.groups))
    width = 0.8 / max(1, len(methods))
    bars = len(row_keys) * max(1, len(methods))
    fig, ax = plt.subplots(figsize=(min(16.0, max(6.0, 0.3 * bars + 2.0)), 4.5 if len(row_keys) > 6 else 4.0))
    cmap = plt.get_cmap("tab10")
    paper_drawn = False
    for i, g in enumerate(report.groups):
        x0 = row_keys.index(g.rows)
        j = methods.index(g.method)
        x = x0 - 0.4 + width * (j + 0.5)
        s = report.stats[(i, metric.name)]
        color = cmap(j % 10)
        label = g.method if x0 == row_keys.index(next(h.rows for h in report.groups if h.method == g.method)) else None
        if s.n:
            err = None
            if math.isfinite(s.ci_low):
                err = [[s.mean - s.ci_low], [s.ci_high - s.mean]]
            ax.bar(x, s.mean, width * 0.9, color=color, alpha=0.75, label=label, yerr=err, capsize=3)
            vals = g.values(metric.name)
            jitter = np.random.default_rng(i).uniform(-width * 0.25, width * 0.25, len(vals))
            ax.scatter(x + jitter, vals, s=8, color="black", alpha=0.5, zorder=3, linewidths=0)
        else:
            ax.bar(x, 0, width * 0.9, color=color, label=label)
        if g.errors:
            ax.annotate(f"{len(g.errors)} failed", (x, 0), xytext=(0, 2), textcoords="offset points",
                        ha="center", fontsize=7, color="red", rotation=90)
        paper = report.paper.get((i, metric.name))
        if paper is not None:
            ax.plot([x - width * 0.45, x + width * 0.45], [paper, paper], color="black", lw=2,
                    label=None if paper_drawn else "paper")
            paper_drawn = True
    ax.set_xticks(range(len(row_keys)))
    if len(report.row_axes) == 1:
        ax.set_xlabel(_axis_title(report, report.row_axes[0]))
        crowded = len(row_keys) > 6
        ax.set_xticklabels([rk[0] for rk in row_keys], fontsize=7 if crowded else 8,
                           rotation=60 if crowded else 0, ha="right" if crowded else "center")
    elif report.row_axes:
        ax.set_xticklabels([", ".join(f"{_axis_title(report, a)}={v}" for a, v in zip(report.row_axes, rk, strict=True))
                            for rk in row_keys], fontsize=8, rotation=30 if len(row_keys) > 4 else 0)
    else:
        ax.set_xticklabels([""])
    ax.set_ylabel(metric.title)
    runs = {len(g.planned) for g in report.groups}
    per_bar = f"{min(runs)}-{max(runs)}" if len(runs) > 1 else str(next(iter(runs), 0))
    ax.set_title(f"{report.spec.suite}: {metric.title}\n{report.seeds} seeds, {per_bar} runs per bar, "
                 f"{report.failed} failed; error bars: 95 % CI of the mean", fontsize=9)
    if len(methods) > 1 or paper_drawn:
        ax.legend(fontsize=7, loc="best")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def write_report(sweep_dir: Path, out_dir: Path | None = None, *, plots: bool = True) -> tuple[SweepReport, Path]:
    """Write summary.csv, summary.md and plots/<metric>.png; returns the report and the folder."""
    report = build_report(sweep_dir)
    target = out_dir or sweep_dir / "report"
    target.mkdir(parents=True, exist_ok=True)
    plot_names: dict[str, str] = {}
    if plots:
        for metric in report.metrics:
            name = f"plots/{_safe(metric.name)}.png"
            plot_metric(report, metric, target / name)
            plot_names[metric.name] = name
    atomic_write_text(target / "summary.csv", summary_csv(report))
    atomic_write_text(target / "summary.md", summary_markdown(report, plot_names))
    return report, target


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
