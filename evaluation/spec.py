"""Sweep specifications: which runs a suite is made of, what they measure, how to report them.

A spec is a YAML file validated by :class:`SweepSpec`::

    suite: table2                          # the suite this spec belongs to (names the output folder)
    description: Fusion policies on the paper's channels
    task: trenchbot.evaluation.adapters.closed_loop:run_channel_trial   # module:function, one run
    revision: 1                            # bump to invalidate earlier results of the same runs
    profile: bench                         # optional base profile (name or path), resolved per run
    profile_overrides: [mission.duration_s=400]
    params: {speed: 0.2}                   # fixed task parameters
    axes:                                  # grid: every combination of every axis
      policy: {values: [traditional, proposed], plugin: fusion, target: profile.fusion.type}
      channel_m: [10, 20, 30]              # shorthand for {values: [...]}
      world: {glob: "data:movingai/maps/*.map", kind: file}
    points:                                # optional explicit list, crossed with the grid axes
      - {theta_deg: 15, tau_m: 0.5, k_failures: 20}
    targets: {theta_deg: profile.slam.params.theta_deg}   # where point keys (or axes) go
    seeds: {count: 5, start: 0}            # or an explicit list [0, 1, 2]
    metrics:
      - {name: time_s, label: Average time, unit: s, better: lower}
    report: {method: policy, rows: [channel_m]}
    paper:                                 # published numbers, compared in the report
      - where: {policy: traditional, channel_m: 10}
        values: {time_s: 79.4}

Every axis value lands at its ``target``: ``params.<dotted.path>`` (the default is
``params.<axis name>``) or ``profile.<dotted.path>`` (a profile override). File axes (``kind:
file``) name files by path (relative to the spec), ``data:<path>`` (the shared reference data
folder, ``$TRENCHBOT_SHARED_DATA``) or a ``glob``; their *content* hash enters the run identity.
Plugin axes (``plugin: <kind>``) are checked against the plugin registry and their distribution
and version enter the run identity.

Bad specs raise :class:`~trenchbot.core.errors.ConfigError` naming the file and key path.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from trenchbot.core.errors import ConfigError
from trenchbot.core.plugin import PluginKind, format_validation_error
from trenchbot.core.profile import apply_override, parse_override
from trenchbot.core.yamlfile import read_yaml_document

SHARED_DATA_ENV = "TRENCHBOT_SHARED_DATA"
SUITES_DIR = Path(__file__).resolve().parent / "suites"
SUITE_PREFIX = "suite:"
DATA_PREFIX = "data:"
RESERVED_PARAMS = ("seed", "run_id", "artifact_dir", "profile")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Axis(_Strict):
    """One swept quantity. ``values`` is a list, or a mapping label -> value."""

    values: list[Any] | dict[str, Any] | None = None
    glob: str | None = Field(None, description="file axes: a glob pattern; values = the sorted matches")
    kind: Literal["value", "file"] = "value"
    plugin: PluginKind | None = Field(None, description="values are plugin names of this kind")
    every: bool = Field(False, description="with 'plugin': every registered plugin of that kind")
    exclude: list[str] = Field(default_factory=list, description="with 'every': names to leave out")
    target: str | None = Field(None, description="params.<path> or profile.<path>; default params.<axis name>")
    label: str | None = Field(None, description="column header in reports; default the axis name")

    @model_validator(mode="after")
    def _one_source(self) -> Axis:
        if self.every and self.plugin is None:
            raise ValueError("'every' needs 'plugin: <kind>'")
        if sum((self.values is not None, self.glob is not None, self.every)) != 1:
            raise ValueError("give exactly one of 'values', 'glob' or 'every: true'")
        if self.glob is not None and self.kind != "file":
            raise ValueError("'glob' needs kind: file")
        if self.values is not None and len(self.values) == 0:
            raise ValueError("an axis needs at least one value")
        if self.target is not None and not self.target.startswith(("params.", "profile.")):
            raise ValueError(f"target must start with 'params.' or 'profile.', got {self.target!r}")
        return self


class SeedRange(_Strict):
    count: int = Field(..., ge=1)
    start: int = Field(0, ge=0)


class Metric(_Strict):
    name: str
    label: str | None = None
    unit: str = ""
    better: Literal["lower", "higher", "none"] = "none"

    @property
    def title(self) -> str:
        base = self.label or self.name
        return f"{base} ({self.unit})" if self.unit else base


class ReportSpec(_Strict):
    method: str | list[str] | None = Field(None, description="axis (or axes) whose values are compared side by side")
    rows: list[str] = Field(default_factory=list, description="axes that split the table into rows")

    @property
    def method_axes(self) -> list[str]:
        if self.method is None:
            return []
        return [self.method] if isinstance(self.method, str) else list(self.method)


class PaperValue(_Strict):
    where: dict[str, Any] = Field(default_factory=dict, description="axis name -> value label")
    values: dict[str, float]
    source: str = ""


class SweepSpec(_Strict):
    suite: str = Field(..., pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    description: str = ""
    task: str = Field(..., description="module:function that performs one run")
    revision: int = 0
    profile: str | None = None
    profile_overrides: list[str] = Field(default_factory=list)
    params: dict[str, Any] = Field(default_factory=dict)
    axes: dict[str, Axis] = Field(default_factory=dict)
    points: list[dict[str, Any]] = Field(default_factory=list)
    targets: dict[str, str] = Field(default_factory=dict, description="axis or point key -> params./profile. path")
    seeds: list[int] | SeedRange = Field(default_factory=lambda: [0])
    metrics: list[Metric] = Field(default_factory=list)
    report: ReportSpec = Field(default_factory=ReportSpec)
    paper: list[PaperValue] = Field(default_factory=list)

    @field_validator("axes", mode="before")
    @classmethod
    def _axis_shorthand(cls, value: Any) -> Any:
        if isinstance(value, Mapping):
            return {k: ({"values": v} if isinstance(v, list) else v) for k, v in value.items()}
        return value

    @field_validator("task")
    @classmethod
    def _task_path(cls, value: str) -> str:
        module, sep, func = value.partition(":")
        if not sep or not module or not func.isidentifier():
            raise ValueError(f"task must look like package.module:function, got {value!r}")
        return value

    @field_validator("seeds")
    @classmethod
    def _seeds_unique(cls, value: list[int] | SeedRange) -> list[int] | SeedRange:
        if isinstance(value, list):
            if not value:
                raise ValueError("at least one seed is needed")
            if len(set(value)) != len(value):
                raise ValueError("seeds must be distinct")
        return value

    @model_validator(mode="after")
    def _names_consistent(self) -> SweepSpec:
        for name in self.axes:
            if name in ("seed", *RESERVED_PARAMS):
                raise ValueError(f"axes.{name}: {name!r} is reserved (seeds are given by 'seeds')")
        point_keys: set[str] = set()
        for i, point in enumerate(self.points):
            if not point:
                raise ValueError(f"points.{i}: an explicit point needs at least one axis value")
            clash = set(point) & set(self.axes)
            if clash:
                raise ValueError(f"points.{i}: {sorted(clash)} also a grid axis; use one or the other")
            reserved = set(point) & {"seed", *RESERVED_PARAMS}
            if reserved:
                raise ValueError(f"points.{i}: {sorted(reserved)} is reserved")
            point_keys |= set(point)
        known = set(self.axes) | point_keys
        for name, target in self.targets.items():
            if name not in known:
                raise ValueError(f"targets.{name}: not an axis (axes: {sorted(known) or 'none'})")
            if not target.startswith(("params.", "profile.")):
                raise ValueError(f"targets.{name}: must start with 'params.' or 'profile.', got {target!r}")
            if name in self.axes and self.axes[name].target is not None:
                raise ValueError(f"targets.{name}: the axis already has a target")
        for i, axis in enumerate(self.report.method_axes):
            if axis not in known:
                raise ValueError(f"report.method.{i}: {axis!r} is not an axis (axes: {sorted(known) or 'none'})")
        for i, axis in enumerate(self.report.rows):
            if axis not in known:
                raise ValueError(f"report.rows.{i}: {axis!r} is not an axis (axes: {sorted(known) or 'none'})")
        metric_names = [m.name for m in self.metrics]
        if len(set(metric_names)) != len(metric_names):
            raise ValueError("metrics: metric names must be distinct")
        for i, ref in enumerate(self.paper):
            for axis in ref.where:
                if axis not in known:
                    raise ValueError(f"paper.{i}.where.{axis}: not an axis (axes: {sorted(known) or 'none'})")
            if metric_names:
                for metric in ref.values:
                    if metric not in metric_names:
                        raise ValueError(f"paper.{i}.values.{metric}: not a metric of this spec")
        return self

    @property
    def seed_list(self) -> list[int]:
        if isinstance(self.seeds, SeedRange):
            return list(range(self.seeds.start, self.seeds.start + self.seeds.count))
        return list(self.seeds)

    def axis_names(self) -> list[str]:
        """Every axis, grid axes first, then the keys of explicit points in order of appearance."""
        names = list(self.axes)
        for point in self.points:
            for key in point:
                if key not in names:
                    names.append(key)
        return names


def suite_names() -> list[str]:
    return sorted(p.stem for p in SUITES_DIR.glob("*.yaml"))


def resolve_spec_path(ref: str | Path) -> Path:
    """``suite:NAME`` -> the shipped spec; anything else is a path."""
    text = str(ref)
    if text.startswith(SUITE_PREFIX):
        name = text[len(SUITE_PREFIX):]
        path = SUITES_DIR / f"{name}.yaml"
        if not path.is_file():
            raise ConfigError(f"unknown suite {name!r} (suites: {', '.join(suite_names()) or 'none'})", source=text)
        return path
    path = Path(text)
    if not path.is_file():
        hint = f"; shipped suites are used as suite:NAME ({', '.join(suite_names())})" if suite_names() else ""
        raise ConfigError(f"no such sweep spec file{hint}", source=text)
    return path


def read_spec_mapping(path: Path) -> dict[str, Any]:
    data = read_yaml_document(path)
    if not isinstance(data, dict):
        raise ConfigError(f"a sweep spec must be a mapping, got {type(data).__name__}", source=str(path))
    return data


def validate_spec(data: Mapping[str, Any], *, source: str = "<spec>") -> SweepSpec:
    try:
        return SweepSpec.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc), source=source) from None


def _format_errors(exc: ValidationError) -> str:
    """Like core's formatter, but our own validators already put the key path into the message."""
    lines = []
    for err in exc.errors():
        if err["type"] == "value_error":
            path = ".".join(str(p) for p in err["loc"])
            msg = str(err["msg"]).removeprefix("Value error, ")
            lines.append(f"{path}: {msg}" if path else msg)
        else:
            lines.append(format_validation_error(ValidationError.from_exception_data(exc.title, [err])))  # type: ignore[list-item]
    return "; ".join(lines)


def load_spec(ref: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> tuple[SweepSpec, Path]:
    """Read, override (``key.path=value``) and validate a spec; returns it and its file."""
    path = resolve_spec_path(ref)
    data = read_spec_mapping(path)
    for text in overrides:
        keys, value = parse_override(text)
        apply_override(data, keys, value)
    return validate_spec(data, source=str(path)), path


def shared_data_dir() -> Path:
    env = os.environ.get(SHARED_DATA_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "shared" / "data"


def resolve_file_ref(ref: str, base: Path, *, key_path: str, source: str) -> Path:
    """A file axis value: ``data:...`` (shared data), an absolute path or a path relative to the spec."""
    if ref.startswith(DATA_PREFIX):
        root = shared_data_dir()
        if not root.is_dir():
            raise ConfigError(
                f"shared data folder {root} is absent (set {SHARED_DATA_ENV})", source=source, key_path=key_path
            )
        path = root / ref[len(DATA_PREFIX):]
    else:
        path = Path(ref)
        if not path.is_absolute():
            path = base / path
    if not path.is_file():
        raise ConfigError(f"no such file: {path}", source=source, key_path=key_path)
    return path.resolve()


def expand_glob(pattern: str, base: Path, *, key_path: str, source: str) -> list[Path]:
    if pattern.startswith(DATA_PREFIX):
        root = shared_data_dir()
        if not root.is_dir():
            raise ConfigError(
                f"shared data folder {root} is absent (set {SHARED_DATA_ENV})", source=source, key_path=key_path
            )
        rel = pattern[len(DATA_PREFIX):]
    else:
        root, rel = (Path("/"), pattern.lstrip("/")) if Path(pattern).is_absolute() else (base, pattern)
    found = sorted(p.resolve() for p in root.glob(rel) if p.is_file())
    if not found:
        raise ConfigError(f"glob {pattern!r} matches no file (under {root})", source=source, key_path=key_path)
    return found
