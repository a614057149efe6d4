"""From a sweep spec to the list of planned runs, each with its content-addressed run id.

A run id is the SHA-256 of the canonical JSON of everything that determines the run's result:

- the trenchbot version, the task (``module:function``) and the distribution + version it ships in;
- the spec's ``revision`` (bump it to invalidate results after changing what a task does);
- the task parameters, with every file replaced by its name and content hash (not its path, so a
  copy of the data elsewhere gives the same ids);
- the resolved profile (``extends`` merged, overrides applied, plugin defaults filled in) and the
  distribution + version of every plugin it instantiates or a plugin axis names;
- the seed.

The host, the time and the git commit are recorded beside each result but are not part of the id.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.metadata
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from trenchbot import __version__
from trenchbot.core.errors import ConfigError, TrenchbotError
from trenchbot.core.plugin import PluginKind
from trenchbot.core.profile import apply_override, load_raw, parse_override, validate_profile
from trenchbot.core.registry import PluginRegistry, default_registry
from trenchbot.evaluation.spec import Axis, SweepSpec, expand_glob, resolve_file_ref
from trenchbot.evaluation.worker import import_task

IDENTITY_SCHEMA = 1


@dataclass(frozen=True, slots=True)
class AxisValue:
    label: str
    value: Any  # JSON-able; for file axes the absolute path as a string
    file_hash: str | None = None


@dataclass(slots=True)
class PlannedRun:
    run_id: str
    point: dict[str, str]  # axis name -> value label (what reports group by)
    seed: int
    params: dict[str, Any]  # task parameters (files as absolute paths); without the reserved keys
    profile: dict[str, Any] | None
    identity: dict[str, Any] = field(repr=False)

    def job_params(self, artifact_dir: Path) -> dict[str, Any]:
        """What the task function receives."""
        out = copy.deepcopy(self.params)
        out["seed"] = self.seed
        out["run_id"] = self.run_id
        out["artifact_dir"] = str(artifact_dir)
        if self.profile is not None:
            out["profile"] = copy.deepcopy(self.profile)
        return out

    def manifest_entry(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "point": self.point, "seed": self.seed}


def canonical_json(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def run_id_of(identity: Mapping[str, Any]) -> str:
    return hashlib.sha256(canonical_json(identity).encode("utf-8")).hexdigest()


@cache
def _file_sha256(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    st = path.stat()
    return _file_sha256(str(path), st.st_size, st.st_mtime_ns)


def distribution_version(dist: str) -> str:
    if dist == "local":
        return "local"
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def module_distribution(module: str) -> str:
    top = module.split(".")[0]
    dists = importlib.metadata.packages_distributions().get(top)
    if dists:
        return sorted(dists)[0]
    return "trenchbot" if top == "trenchbot" else "local"


def _value_label(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return repr(value)
    return canonical_json(value)


def _set_path(data: dict[str, Any], dotted: str, value: Any, *, key_path: str) -> None:
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"cannot set {dotted!r}: {part!r} is not a mapping", key_path=key_path)
        node = child
    node[parts[-1]] = value


class Planner:
    """Expands a spec into :class:`PlannedRun` objects; profiles are resolved once per variant."""

    def __init__(self, spec: SweepSpec, spec_path: Path | None, registry: PluginRegistry | None = None) -> None:
        self.spec = spec
        self.source = str(spec_path) if spec_path is not None else "<spec>"
        self.base = spec_path.resolve().parent if spec_path is not None else Path.cwd()
        self._registry = registry
        self._profiles: dict[str, dict[str, Any]] = {}

    @property
    def registry(self) -> PluginRegistry:
        if self._registry is None:
            self._registry = default_registry()
        return self._registry

    # ------------------------------------------------------------------ axes

    def axis_values(self, name: str, axis: Axis) -> list[AxisValue]:
        key = f"axes.{name}"
        raw: list[tuple[str | None, Any, str]] = []
        if axis.glob is not None:
            paths = expand_glob(axis.glob, self.base, key_path=f"{key}.glob", source=self.source)
            raw = [(None, str(p), f"{key}.glob") for p in paths]
        elif axis.every:
            assert axis.plugin is not None
            names = [n for n in self.registry.names(axis.plugin) if n not in axis.exclude]
            if not names:
                raise ConfigError(f"no registered {axis.plugin} plugin left", source=self.source, key_path=key)
            raw = [(None, n, f"{key}.every") for n in names]
        elif isinstance(axis.values, dict):
            raw = [(str(label), v, f"{key}.values.{label}") for label, v in axis.values.items()]
        else:
            assert axis.values is not None
            raw = [(None, v, f"{key}.values.{i}") for i, v in enumerate(axis.values)]
        out: list[AxisValue] = []
        for label, value, where in raw:
            out.append(self._axis_value(axis, label, value, where))
        labels = [v.label for v in out]
        dupes = sorted({lab for lab in labels if labels.count(lab) > 1})
        if dupes:
            raise ConfigError(f"two values share the label(s) {dupes}; give labels as a mapping",
                              source=self.source, key_path=key)
        return out

    def _axis_value(self, axis: Axis, label: str | None, value: Any, where: str) -> AxisValue:
        if axis.kind == "file":
            if isinstance(value, dict) and value and all(isinstance(v, str) for v in value.values()):
                # a file group: role -> file (a log and its ground truth, a scenario and its map)
                paths = {role: resolve_file_ref(ref, self.base, key_path=f"{where}.{role}", source=self.source)
                         for role, ref in value.items()}
                first = next(iter(paths.values()))
                return AxisValue(label or first.name.split(".")[0], {r: str(p) for r, p in paths.items()},
                                 canonical_json({r: [p.name, file_sha256(p)] for r, p in paths.items()}))
            if not isinstance(value, str):
                raise ConfigError(f"a file axis value must be a path or a mapping role -> path, got {value!r}",
                                  source=self.source, key_path=where)
            path = resolve_file_ref(value, self.base, key_path=where, source=self.source)
            return AxisValue(label or path.name.split(".")[0], str(path), file_sha256(path))
        if axis.plugin is not None:
            if not isinstance(value, str):
                raise ConfigError(f"a plugin name must be a string, got {value!r}", source=self.source, key_path=where)
            self._plugin_entry(axis.plugin, value, where)
        try:
            canonical_json(value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"value is not plain data: {exc}", source=self.source, key_path=where) from None
        return AxisValue(label or _value_label(value), value)

    def _plugin_entry(self, kind: PluginKind, name: str, where: str) -> tuple[str, str]:
        try:
            self.registry.get(kind, name)
        except TrenchbotError as exc:
            raise ConfigError(str(exc), source=self.source, key_path=where) from None
        entry = self.registry.index[kind][name]
        return entry.distribution, distribution_version(entry.distribution)

    # ------------------------------------------------------------------ points

    def points(self) -> list[list[tuple[str, Axis, AxisValue]]]:
        """Every combination: explicit points (or one empty point) x the grid axes."""
        grid_axes = [(name, axis, self.axis_values(name, axis)) for name, axis in self.spec.axes.items()]
        explicit: list[list[tuple[str, Axis, AxisValue]]] = []
        for i, point in enumerate(self.spec.points or [{}]):
            entries = []
            for name, value in point.items():
                axis = Axis(values=[value])
                entries.append((name, axis, self._axis_value(axis, None, value, f"points.{i}.{name}")))
            explicit.append(entries)
        combos = []
        for fixed in explicit:
            for chosen in itertools.product(*[[(n, a, v) for v in vals] for n, a, vals in grid_axes]):
                combos.append([*chosen, *fixed])
        return combos

    # ------------------------------------------------------------------ runs

    def plan(self) -> list[PlannedRun]:
        task_module = self.spec.task.partition(":")[0]
        import_task(self.spec.task)
        task_dist = module_distribution(task_module)
        runs: list[PlannedRun] = []
        seen: dict[str, PlannedRun] = {}
        for combo in self.points():
            params = copy.deepcopy(self.spec.params)
            identity_params = copy.deepcopy(self.spec.params)
            profile_sets: list[tuple[str, Any]] = []
            plugins: set[tuple[str, str, str, str]] = set()
            point: dict[str, str] = {}
            for name, axis, value in combo:
                point[name] = value.label
                target = axis.target or self.spec.targets.get(name) or f"params.{name}"
                where = f"axes.{name}.target"
                if target.startswith("profile."):
                    profile_sets.append((target[len("profile."):], value.value))
                else:
                    dotted = target[len("params."):]
                    _set_path(params, dotted, value.value, key_path=where)
                    ident: Any = value.value
                    if value.file_hash and isinstance(value.value, dict):
                        ident = {"files": json.loads(value.file_hash)}
                    elif value.file_hash:
                        ident = {"file": Path(value.value).name, "sha256": value.file_hash}
                    _set_path(identity_params, dotted, ident, key_path=where)
                if axis.plugin is not None:
                    dist, version = self._plugin_entry(axis.plugin, value.value, f"axes.{name}")
                    plugins.add((axis.plugin.value, value.value, dist, version))
            for seed in self.spec.seed_list:
                profile = self.resolve_profile(profile_sets, seed) if self.spec.profile else None
                run_plugins = set(plugins)
                if profile is not None:
                    run_plugins |= self._profile_plugins(profile)
                identity = {
                    "schema": IDENTITY_SCHEMA,
                    "trenchbot": __version__,
                    "task": self.spec.task,
                    "task_distribution": [task_dist, distribution_version(task_dist)],
                    "revision": self.spec.revision,
                    "params": identity_params,
                    "profile": profile,
                    "plugins": sorted(list(p) for p in run_plugins),
                    "seed": seed,
                }
                run = PlannedRun(run_id_of(identity), dict(point), seed, copy.deepcopy(params), profile, identity)
                if run.run_id in seen:
                    raise ConfigError(
                        f"two planned runs are identical ({seen[run.run_id].point} and {run.point}, seed {seed}): "
                        "an axis value does not change the run", source=self.source, key_path="axes")
                seen[run.run_id] = run
                runs.append(run)
        return runs

    def resolve_profile(self, sets: Sequence[tuple[str, Any]], seed: int) -> dict[str, Any]:
        key = canonical_json([list(s) for s in sets] + [seed])
        if key not in self._profiles:
            assert self.spec.profile is not None
            ref = self.spec.profile
            candidate = self.base / ref
            data, path = load_raw(candidate if candidate.is_file() else ref)
            for text in self.spec.profile_overrides:
                keys, value = parse_override(text)
                apply_override(data, keys, value)
            for dotted, value in sets:
                apply_override(data, dotted.split("."), copy.deepcopy(value))
            data["seed"] = seed
            try:
                profile = validate_profile(data, source=f"{path} (for {self.source})", registry=self.registry)
            except ConfigError as exc:
                raise ConfigError(str(exc), key_path="profile") from None
            self._profiles[key] = profile.resolved_dict()
        return copy.deepcopy(self._profiles[key])

    def _profile_plugins(self, profile: dict[str, Any]) -> set[tuple[str, str, str, str]]:
        from trenchbot.core.profile import Profile

        out = set()
        for key_path, kind, spec in Profile.model_validate(profile).instances():
            dist, version = self._plugin_entry(kind, spec.type, f"profile:{key_path}")
            out.add((kind.value, spec.type, dist, version))
        return out


def plan_runs(spec: SweepSpec, spec_path: Path | None = None, registry: PluginRegistry | None = None) -> list[PlannedRun]:
    return Planner(spec, spec_path, registry).plan()
