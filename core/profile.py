"""Profiles: YAML files that say which plugin fills each box of the pipeline, and with what.

A profile maps *instance ids* to a plugin *type* plus *params* (Nav2 style), so two configurations
of one algorithm can run side by side::

    name: bench
    extends: base            # another profile, by name or path; mappings merge, lists replace
    seed: 7
    clock: simulated         # or wall
    robot: {length: 0.50, width: 0.30, ...}
    devices:
      sim: {type: trench-sim, params: {world: straight-30}}
      lidar: {type: fake-lidar, params: {sim: sim}}
    perception:
      pseudo-laser: {type: pseudo-laser-paper}
    slam: {type: adaptive, params: {theta_deg: 5}}
    planner: {type: forward-astar}
    controllers:
      tracker: {type: pid-tracker}
    fusion: {type: proposed}
    mission: {duration_s: 60}

Loading validates in two passes: the structure (pydantic), then every ``type`` against the plugin
registry and every ``params`` against that plugin's ``Config``. Errors are :class:`ConfigError`
naming the file, the key path and what is allowed.
"""

from __future__ import annotations

import copy
import difflib
import importlib.resources
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from trenchbot.core.errors import ConfigError, UnknownPluginError
from trenchbot.core.messages import Attitude, Transform3D
from trenchbot.core.plugin import PluginConfig, PluginKind, format_validation_error
from trenchbot.core.registry import PluginRegistry, default_registry, unknown_name_message
from trenchbot.core.safety import SafetySpec
from trenchbot.core.yamlfile import read_yaml_document

PROFILE_PATH_ENV = "TRENCHBOT_PROFILE_PATH"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Mount(_Strict):
    """A sensor's pose on the robot, in ``base_link`` (m, degrees)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0

    def transform(self) -> Transform3D:
        att = Attitude(math.radians(self.roll_deg), math.radians(self.pitch_deg), math.radians(self.yaw_deg))
        return Transform3D(self.x, self.y, self.z, att)


def _default_mounts() -> dict[str, Mount]:
    return {
        "lidar": Mount(x=0.0, z=0.16),
        "depth": Mount(x=0.22, z=0.25),
        "imu": Mount(x=0.0, z=0.06),
        "ir": Mount(x=0.20, z=0.30),
        "hd": Mount(x=0.20, z=0.30),
    }


class RobotSpec(_Strict):
    """Geometry and limits of the crawler. Defaults are the paper's robot (section 3.2, 4)."""

    length: float = Field(0.50, gt=0, description="body length, m")
    width: float = Field(0.30, gt=0, description="body width, m")
    body_height: float = Field(0.12, gt=0, description="chassis height, m")
    top_height: float = Field(0.35, gt=0, description="highest point incl. sensor mast, m")
    track_width: float = Field(0.25, gt=0, description="distance between track centres, m")
    mass_kg: float = Field(8.45, gt=0)
    max_step: float = Field(0.09, ge=0, description="largest climbable step, m")
    max_slope_deg: float = Field(35.0, gt=0, le=90)
    max_gap: float = Field(0.25, ge=0)
    max_linear_speed: float = Field(0.4, gt=0, description="m/s")
    max_angular_speed: float = Field(1.0, gt=0, description="rad/s")
    max_linear_accel: float = Field(0.5, gt=0, description="m/s^2")
    max_angular_accel: float = Field(2.0, gt=0, description="rad/s^2")
    cruise_speed: float = Field(0.2, gt=0, description="the paper's experiments: 0.2 m/s")
    cruise_turn_rate: float = Field(0.1, gt=0, description="the paper's experiments: 0.1 rad/s")
    min_turning_radius: float = Field(0.0, ge=0, description="0 = turns on the spot")
    sensors: dict[str, Mount] = Field(default_factory=_default_mounts)

    @property
    def inscribed_radius(self) -> float:
        return self.width / 2

    @property
    def circumscribed_radius(self) -> float:
        return math.hypot(self.length / 2, self.width / 2)

    def mount(self, sensor: str) -> Mount:
        try:
            return self.sensors[sensor]
        except KeyError:
            raise ConfigError(
                f"no mount for sensor {sensor!r} (known: {', '.join(sorted(self.sensors))})",
                key_path="robot.sensors",
            ) from None


class PluginSpec(_Strict):
    """One plugin instance: its type (the plugin's registered name) and parameters."""

    type: str
    params: dict[str, Any] = Field(default_factory=dict)
    enabled: bool = True


#: the longest mission a profile may ask for (s, about 31.7 years): replays use it as "to the end of the log"
MAX_MISSION_DURATION_S = 1.0e9
#: the fastest control loop a profile may ask for (Hz)
MAX_CONTROL_RATE_HZ = 1000.0


class MissionSpec(BaseModel):
    """Mission settings. Every key is declared: an unknown one (a typo such as ``duraton_s``) is an
    error naming the key path, the allowed keys and the closest one; values must be finite."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    duration_s: float = Field(60.0, gt=0, le=MAX_MISSION_DURATION_S,
                              description="simulated or wall seconds before the run stops (at most 1e9)")
    control_rate_hz: float = Field(10.0, gt=0, le=MAX_CONTROL_RATE_HZ)
    stop_when_finished: bool = Field(True, description="stop when every finite device (a log) is done")
    safety: SafetySpec = Field(
        default_factory=SafetySpec, description="the stale-input guard: wait for sensors while an input is old"
    )


class LoggingSpec(_Strict):
    level: Literal["debug", "info", "warning", "error"] = "info"
    output_dir: str | None = None


class Profile(_Strict):
    """A resolved profile (after ``extends`` and overrides)."""

    name: str
    description: str = ""
    seed: int = 0
    clock: Literal["simulated", "wall"] = "simulated"
    robot: RobotSpec = Field(default_factory=RobotSpec)
    devices: dict[str, PluginSpec] = Field(default_factory=dict)
    perception: dict[str, PluginSpec] = Field(default_factory=dict)
    slam: PluginSpec | None = None
    planner: PluginSpec | None = None
    controllers: dict[str, PluginSpec] = Field(default_factory=dict)
    fusion: PluginSpec | None = None
    observers: dict[str, PluginSpec] = Field(default_factory=dict)
    chassis: str | None = Field(None, description="instance id of the device that drives the tracks")
    mission: MissionSpec = Field(default_factory=MissionSpec)
    logging: LoggingSpec = Field(default_factory=LoggingSpec)
    shortcuts: dict[str, list[str]] = Field(
        default_factory=dict,
        description="command-line shortcut -> the key paths it sets, e.g. world: [devices.sim.params.world]",
    )

    @model_validator(mode="after")
    def _instance_ids_are_unique(self) -> Profile:
        seen: dict[str, str] = {}
        for key_path, _, _ in self.instances():
            iid = key_path.split(".", 1)[-1]
            if iid in seen:
                raise ValueError(f"instance id {iid!r} is used twice: {seen[iid]} and {key_path}")
            seen[iid] = key_path
        return self

    @model_validator(mode="after")
    def _chassis_is_a_device(self) -> Profile:
        if self.chassis is not None and self.chassis not in self.devices:
            raise ValueError(
                f"chassis {self.chassis!r} is not a device of this profile (devices: {', '.join(self.devices) or 'none'})"
            )
        return self

    def instances(self) -> Iterator[tuple[str, PluginKind, PluginSpec]]:
        """(key path, kind, spec) of every enabled instance, in bring-up order."""
        for iid, spec in self.devices.items():
            yield f"devices.{iid}", PluginKind.DEVICE, spec
        for iid, spec in self.perception.items():
            yield f"perception.{iid}", PluginKind.PERCEPTION, spec
        if self.slam is not None:
            yield "slam", PluginKind.SLAM, self.slam
        if self.planner is not None:
            yield "planner", PluginKind.PLANNER, self.planner
        for iid, spec in self.controllers.items():
            yield f"controllers.{iid}", PluginKind.CONTROLLER, spec
        if self.fusion is not None:
            yield "fusion", PluginKind.FUSION, self.fusion
        for iid, spec in self.observers.items():
            yield f"observers.{iid}", PluginKind.OBSERVER, spec

    def resolved_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


# --------------------------------------------------------------------------- finding profiles


def builtin_profile_dir() -> Path:
    return Path(str(importlib.resources.files("trenchbot.profiles")))


def profile_search_path() -> list[Path]:
    extra = [Path(p) for p in os.environ.get(PROFILE_PATH_ENV, "").split(os.pathsep) if p]
    return [*extra, builtin_profile_dir()]


def available_profiles() -> dict[str, Path]:
    """Profile name -> file, earlier search-path entries first."""
    found: dict[str, Path] = {}
    for folder in profile_search_path():
        if folder.is_dir():
            for file in sorted(folder.glob("*.yaml")):
                found.setdefault(file.stem, file)
    return found


def find_profile(ref: str, relative_to: Path | None = None) -> Path:
    """A profile reference is a path to a YAML file, or a name on the profile search path."""
    candidates = []
    as_path = Path(ref)
    if relative_to is not None and not as_path.is_absolute():
        candidates += [relative_to / as_path, relative_to / f"{ref}.yaml"]
    candidates.append(as_path)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    known = available_profiles()
    if ref in known:
        return known[ref]
    raise ConfigError(unknown_name_message("profile", ref, known).replace(" plugin", ""), source=ref)


# --------------------------------------------------------------------------- loading


def read_yaml(path: Path) -> dict[str, Any]:
    data = read_yaml_document(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"a profile must be a mapping, got {type(data).__name__}", source=str(path))
    return data


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Mappings merge key by key; anything else (lists included) is replaced.

    Order matters for pipeline sections (perception stages run in profile order): the merged
    mapping has the override's keys first, in the override's order, then the base's other keys.
    So an extending profile that lists a chain of stages gets exactly that chain order.
    """
    merged: dict[str, Any] = {}
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), Mapping):
            merged[key] = deep_merge(base[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    for key, value in base.items():
        if key not in merged:
            merged[key] = copy.deepcopy(value)
    return merged


def load_raw(ref: str | Path, *, _chain: tuple[Path, ...] = ()) -> tuple[dict[str, Any], Path]:
    """The profile's mapping with its ``extends`` chain merged in (no validation yet)."""
    path = find_profile(str(ref), _chain[-1].parent if _chain else None).resolve()
    if path in _chain:
        cycle = " -> ".join(p.name for p in (*_chain, path))
        raise ConfigError(f"extends forms a cycle: {cycle}", source=str(path), key_path="extends")
    data = read_yaml(path)
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError("extends must be a profile name or path", source=str(path), key_path="extends")
        base, _ = load_raw(parent, _chain=(*_chain, path))
        base.pop("name", None)
        base.pop("description", None)
        data = deep_merge(base, data)
    data.setdefault("name", path.stem)
    return data, path


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.0.c=value`` -> (['a', 'b', '0', 'c'], value parsed as YAML)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} must look like key.path=value", source="--set")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return [part for part in key.strip().split(".")], value


def apply_override(data: dict[str, Any], path: Sequence[str], value: Any) -> None:
    """Set ``value`` at ``path``; numeric parts index lists, ``+`` appends to a list."""
    node: Any = data
    dotted = ".".join(path)
    for i, part in enumerate(path):
        last = i == len(path) - 1
        if isinstance(node, list):
            if part == "+":
                index = len(node)
                node.append({} if not last else None)
            else:
                try:
                    index = int(part)
                except ValueError:
                    raise ConfigError(f"{part!r} is not a list index", source="--set", key_path=dotted) from None
                if not -len(node) <= index < len(node):
                    raise ConfigError(
                        f"list index {index} out of range (length {len(node)})", source="--set", key_path=dotted
                    )
            if last:
                node[index] = value
            else:
                if not isinstance(node[index], (dict, list)):
                    node[index] = {}
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if not isinstance(node.get(part), (dict, list)):
                    node[part] = {}
                node = node[part]
        else:
            raise ConfigError("cannot set a key inside a scalar", source="--set", key_path=dotted)


def expand_shortcuts(data: Mapping[str, Any], shortcuts: Mapping[str, Any], *, source: str) -> list[str]:
    """``{"world": "w.yaml"}`` -> ``["devices.sim.params.world=w.yaml"]`` via the profile's ``shortcuts``."""
    declared = data.get("shortcuts") or {}
    out: list[str] = []
    for name, value in shortcuts.items():
        if value is None:
            continue
        if name not in declared:
            known = ", ".join(sorted(declared)) or "none"
            raise ConfigError(f"this profile has no --{name} shortcut (shortcuts: {known})", source=source)
        targets = declared[name]
        for key_path in [targets] if isinstance(targets, str) else targets:
            out.append(f"{key_path}={yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}")
    return out


def load_profile(
    ref: str | Path,
    overrides: Sequence[str] = (),
    *,
    registry: PluginRegistry | None = None,
    validate_plugins: bool = True,
    shortcuts: Mapping[str, Any] | None = None,
) -> Profile:
    """Load, merge, override and validate a profile. Raises :class:`ConfigError`.

    ``shortcuts`` (from command-line options such as ``--world``) are expanded through the
    profile's ``shortcuts:`` section and applied before ``overrides``.
    """
    data, path = load_raw(ref)
    expanded = expand_shortcuts(data, shortcuts or {}, source=str(path))
    for text in [*expanded, *overrides]:
        keys, value = parse_override(text)
        apply_override(data, keys, value)
    return validate_profile(data, source=str(path), registry=registry, validate_plugins=validate_plugins)


def validate_profile(
    data: Mapping[str, Any],
    *,
    source: str = "<profile>",
    registry: PluginRegistry | None = None,
    validate_plugins: bool = True,
) -> Profile:
    unknown = unknown_keys(data)
    problems = [f"{path}: {message}" for _, _, path, message in unknown]
    known = drop_keys(data, [(section, key) for section, key, _, _ in unknown]) if unknown else data
    try:
        profile = Profile.model_validate(dict(known))
    except ValidationError as exc:
        problems.append(format_validation_error(exc))
    if problems:
        raise ConfigError("; ".join(problems), source=source, key_path=unknown[0][2] if unknown else None)
    if validate_plugins:
        check_plugins(profile, registry or default_registry(), source=source)
    return profile


def unknown_key_message(key: str, allowed: Sequence[str]) -> str:
    """``unknown key 'duraton_s' (allowed: ...); did you mean 'duration_s'?``"""
    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown key {key!r} (allowed: {', '.join(sorted(allowed))}){hint}"


def unknown_keys(data: Mapping[str, Any]) -> list[tuple[str, Any, str, str]]:
    """(section, key, key path, message) of every unknown key at the top level and in ``mission``, ``robot`` and
    ``logging``; the message lists the allowed keys and the closest one (did you mean)."""
    sections: list[tuple[str, Any, type[BaseModel]]] = [("", data, Profile)]
    nested: tuple[tuple[str, type[BaseModel]], ...] = (
        ("mission", MissionSpec), ("robot", RobotSpec), ("logging", LoggingSpec)
    )
    for name, model in nested:
        sections.append((name, data.get(name), model))
    found: list[tuple[str, Any, str, str]] = []
    for name, section, model in sections:
        if not isinstance(section, Mapping):
            continue
        allowed = list(model.model_fields)
        for key in section:
            if str(key) not in model.model_fields:
                path = f"{name}.{key}" if name else str(key)
                found.append((name, key, path, unknown_key_message(str(key), allowed)))
    return found


def drop_keys(data: Mapping[str, Any], keys: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    """A copy of ``data`` without the (section, key) pairs ``keys`` (section "" = the top level)."""
    out: dict[str, Any] = dict(data)
    for section, key in keys:
        if not section:
            out.pop(key, None)
        elif isinstance(out.get(section), Mapping):
            out[section] = {k: v for k, v in out[section].items() if k != key}
    return out


def empty_profile_reason(profile: Profile) -> str | None:
    """Why ``profile`` has nothing to run (no enabled plugin instance at all), or None when it has some."""
    if any(spec.enabled for _, _, spec in profile.instances()):
        return None
    return (f"profile {profile.name!r} has nothing to run: no enabled devices, perception, slam, planner, "
            "controllers, fusion or observers (extend a runnable profile, e.g. 'extends: bench')")


def require_runnable(profile: Profile, *, source: str | None = None) -> None:
    """:class:`ConfigError` for a profile with nothing to run (``trenchbot run`` refuses it)."""
    reason = empty_profile_reason(profile)
    if reason is not None:
        raise ConfigError(reason, source=source)


def check_plugins(profile: Profile, registry: PluginRegistry, *, source: str) -> None:
    """Every ``type`` is a registered plugin of its kind and every ``params`` fits its Config.

    Params are normalised in place to the plugin's validated values, defaults included, so the
    resolved profile written beside a run's outputs records every parameter that was used.
    """
    errors: list[str] = []
    for key_path, kind, spec in profile.instances():
        try:
            cls = registry.get(kind, spec.type)
        except UnknownPluginError as exc:
            errors.append(f"{key_path}.type: {exc}")
            continue
        except Exception as exc:
            errors.append(f"{key_path}.type: {exc}")
            continue
        try:
            config: PluginConfig = cls.Config.model_validate(spec.params)
        except ValidationError as exc:
            errors.append(format_validation_error(exc, prefix=f"{key_path}.params"))
            continue
        spec.params = config.model_dump(mode="json")
    if errors:
        raise ConfigError("; ".join(errors), source=source)
