"""The world model: what a cable trench is made of, as pydantic models that load from YAML.

Positions along the trench use *trench coordinates*: ``at`` is the arc length (m) along the
centre line of a channel (channel 0 is the main trench; channel ``k`` is junction ``k - 1``),
``offset`` the lateral distance from the centre line (m, positive to the left when looking
along the channel), heights are metres above the local floor. The main trench starts at the
world origin heading +x, floor base at z = 0.

Loading (:func:`load_world`) validates the structure (wrong or unknown keys, unknown obstacle
types, non-finite numbers) and then the geometry (brackets outside the trench, obstacles past its
end...). Every problem is a :class:`~trenchbot.core.errors.ConfigError` naming the file and the key
path.

Sizes and counts are bounded so that building the simulator's scene stays within seconds and
about a gigabyte: a channel is at most ``MAX_CHANNEL_LENGTH_M`` (1000 m) long, ``MAX_WIDTH_M``
(5 m) wide and ``MAX_DEPTH_M`` (5 m) deep, brackets are at least ``MIN_BRACKET_SPACING_M``
(0.2 m) apart and at most ``MAX_BRACKET_ARMS`` (20 000) arms in all, debris heaps hold at most
``MAX_DEBRIS_STONES`` (10 000) stones together, and every list of features has a maximum length (``MAX_SECTIONS``, ``MAX_JUNCTIONS``, ``MAX_FEATURES``, ``MAX_FLOOR_FEATURES``,
``MAX_DYNAMIC``, ``MAX_KEYFRAMES``).
"""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from trenchbot.core.errors import ConfigError
from trenchbot.core.fileio import atomic_write_text
from trenchbot.core.plugin import format_validation_error
from trenchbot.core.yamlfile import read_yaml_document

#: longest channel (main trench: all sections together; a junction's branch), m
MAX_CHANNEL_LENGTH_M = 1000.0
#: widest channel and deepest trench, m
MAX_WIDTH_M = 5.0
MAX_DEPTH_M = 5.0
#: closest bracket spacing, m, and most bracket arms in a world (positions x heights x sides x channels)
MIN_BRACKET_SPACING_M = 0.2
MAX_BRACKET_ARMS = 20_000
#: most debris stones in a world (the ``count`` of every debris heap together)
MAX_DEBRIS_STONES = 10_000
#: most trench sections and junctions
MAX_SECTIONS = 200
MAX_JUNCTIONS = 20
#: most entries of each list of features (obstacles, cables, pools, gas sources, hot spots, slopes...)
MAX_FEATURES = 1000
#: most pits and bumps together (each one touches the whole floor height field of its channel)
MAX_FLOOR_FEATURES = 500
#: most moving obstacles, and keyframes of one
MAX_DYNAMIC = 100
MAX_KEYFRAMES = 10_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# --------------------------------------------------------------------------- trench layout


class StraightSection(_Strict):
    type: Literal["straight"] = "straight"
    length: float = Field(10.0, gt=0, le=MAX_CHANNEL_LENGTH_M, description="m")


class BendSection(_Strict):
    type: Literal["bend"] = "bend"
    angle_deg: float = Field(90.0, description="turn angle, positive = to the left")
    radius: float = Field(2.0, gt=0, le=100.0, description="radius of the centre line, m")


Section = Annotated[StraightSection | BendSection, Field(discriminator="type")]


class Junction(_Strict):
    """A side channel leaving the main trench at right angles through an opening in one wall."""

    at: float = Field(..., ge=0, description="arc length of the branch's centre line on the main trench, m")
    side: Literal["left", "right"] = "left"
    length: float = Field(5.0, gt=0, le=MAX_CHANNEL_LENGTH_M, description="length of the branch from the main wall, m")
    width: float = Field(1.0, gt=0, le=MAX_WIDTH_M, description="m")


class TrenchLayout(_Strict):
    width: float = Field(1.2, gt=0, le=MAX_WIDTH_M, description="wall to wall, m")
    depth: float = Field(1.5, gt=0, le=MAX_DEPTH_M, description="floor to cover, m")
    sections: list[Section] = Field(  # type: ignore[arg-type]
        default_factory=lambda: [StraightSection(length=30.0)], min_length=1, max_length=MAX_SECTIONS
    )
    junctions: list[Junction] = Field(default_factory=list, max_length=MAX_JUNCTIONS)
    end_walls: bool = Field(True, description="close both ends of every channel with a wall")


# --------------------------------------------------------------------------- floor


class Roughness(_Strict):
    amplitude: float = Field(0.005, ge=0, le=1.0, description="standard deviation of the floor height, m")
    correlation: float = Field(0.3, gt=0, le=10.0, description="correlation length, m")


class Slope(_Strict):
    """A ramp of the floor: over [at, at + length] the floor rises (or falls, negative angle)."""

    at: float = Field(..., ge=0)
    length: float = Field(..., gt=0)
    angle_deg: float = Field(..., ge=-89, le=89)
    channel: int = Field(0, ge=0)


class Step(_Strict):
    """An abrupt change of floor level at ``at`` (a kerb, a slab edge). Negative = drop."""

    at: float = Field(..., ge=0)
    height: float = Field(...)
    channel: int = Field(0, ge=0)


class Pit(_Strict):
    """A round depression (or, for ``Bump``, a mound) with a smooth cosine profile."""

    at: float = Field(..., ge=0)
    offset: float = 0.0
    radius: float = Field(0.3, gt=0)
    depth: float = Field(0.05, gt=0)
    channel: int = Field(0, ge=0)


class Bump(_Strict):
    at: float = Field(..., ge=0)
    offset: float = 0.0
    radius: float = Field(0.3, gt=0)
    height: float = Field(0.03, gt=0)
    channel: int = Field(0, ge=0)


class SandPatch(_Strict):
    """Loose sand over [start, end]: extra roughness and track slip."""

    start: float = Field(..., ge=0)
    end: float = Field(..., gt=0)
    slip: float = Field(0.15, ge=0, lt=1, description="fraction of track speed lost")
    roughness: float = Field(0.015, ge=0, le=1.0, description="extra height standard deviation, m")
    channel: int = Field(0, ge=0)


class FloorSpec(_Strict):
    roughness: Roughness = Field(default_factory=Roughness)
    slopes: list[Slope] = Field(default_factory=list, max_length=MAX_FEATURES)
    steps: list[Step] = Field(default_factory=list, max_length=MAX_FEATURES)
    pits: list[Pit] = Field(default_factory=list, max_length=MAX_FLOOR_FEATURES)
    bumps: list[Bump] = Field(default_factory=list, max_length=MAX_FLOOR_FEATURES)
    sand: list[SandPatch] = Field(default_factory=list, max_length=MAX_FEATURES)


# --------------------------------------------------------------------------- brackets and cables


class BracketSpec(_Strict):
    """Cantilever cable brackets on the walls, at ``spacing`` along the trench and at each height."""

    enabled: bool = True
    spacing: float = Field(1.0, ge=MIN_BRACKET_SPACING_M, description="m along the trench (at least 0.2)")
    start: float = Field(0.5, ge=0, description="first bracket, m along the trench")
    heights: list[float] = Field(default_factory=lambda: [0.3, 0.6, 0.9, 1.2], max_length=20, description="m above floor")
    depth: float = Field(0.2, gt=0, description="how far an arm reaches out from the wall, m")
    thickness: float = Field(0.04, gt=0, description="arm section, m")
    sides: Literal["both", "left", "right"] = "both"
    cables_per_arm: int = Field(2, ge=0, le=6, description="cables lying on each arm, run along the wall")
    cable_diameter: float = Field(0.05, gt=0)
    channels: list[int] = Field(default_factory=lambda: [0], max_length=MAX_JUNCTIONS + 1,
                                description="channels that carry brackets")


class HangingCable(_Strict):
    """A cable that droops across the channel (or along it), lowest point ``height`` above the floor."""

    at: float = Field(..., ge=0)
    height: float = Field(0.25, gt=0, description="lowest point above the floor, m")
    sag: float = Field(0.15, ge=0, description="how much higher its ends are, m")
    diameter: float = Field(0.03, gt=0)
    direction: Literal["across", "along"] = "across"
    span: float = Field(1.0, gt=0, description="length of an 'along' cable, m")
    offset: float = Field(0.0, description="lateral position of an 'along' cable, m")
    channel: int = Field(0, ge=0)


# --------------------------------------------------------------------------- obstacles


class _Placed(_Strict):
    at: float = Field(..., ge=0)
    offset: float = 0.0
    yaw_deg: float = 0.0
    channel: int = Field(0, ge=0)


class BoxObstacle(_Placed):
    type: Literal["box"] = "box"
    size: tuple[float, float, float] = Field((0.3, 0.3, 0.3), description="length (along), width, height, m")


class CylinderObstacle(_Placed):
    """An upright cylinder (a post, a drum)."""

    type: Literal["cylinder"] = "cylinder"
    radius: float = Field(0.1, gt=0)
    height: float = Field(0.4, gt=0)


class PipeObstacle(_Placed):
    """A pipe lying on the floor; ``yaw_deg`` 90 (default) lies across the trench."""

    type: Literal["pipe"] = "pipe"
    diameter: float = Field(0.1, gt=0)
    length: float = Field(0.8, gt=0)
    elevation: float = Field(0.0, ge=0, description="height of its underside above the floor, m")
    yaw_deg: float = 90.0


class DebrisObstacle(_Placed):
    """A heap of rubble: ``count`` random stones of up to ``size`` m within ``radius``."""

    type: Literal["debris"] = "debris"
    radius: float = Field(0.2, gt=0)
    size: float = Field(0.08, gt=0)
    count: int = Field(6, ge=1, le=100)


Obstacle = Annotated[
    BoxObstacle | CylinderObstacle | PipeObstacle | DebrisObstacle, Field(discriminator="type")
]


class Keyframe(_Strict):
    t: float = Field(..., ge=0)
    at: float = Field(..., ge=0)
    offset: float = 0.0


class DynamicObstacle(_Strict):
    """A moving thing (a worker, an animal, a cart) with scripted motion.

    ``motion``: ``crossing`` goes from wall to wall at ``at`` and back, ``speed`` m/s;
    ``along`` moves along the trench from ``at`` at ``speed`` (negative = towards the start);
    ``stop`` moves like ``along`` but halts at ``stop_at`` for ``stop_duration`` s, then goes on;
    ``keyframes`` interpolates the listed (t, at, offset) points linearly and holds the last.
    """

    type: Literal["box", "cylinder"] = "cylinder"
    motion: Literal["crossing", "along", "stop", "keyframes"] = "crossing"
    at: float = Field(5.0, ge=0)
    offset: float = 0.0
    speed: float = Field(0.3, description="m/s")
    start_time: float = Field(0.0, ge=0)
    stop_at: float = Field(0.0, ge=0)
    stop_duration: float = Field(5.0, ge=0)
    keyframes: list[Keyframe] = Field(default_factory=list, max_length=MAX_KEYFRAMES)
    radius: float = Field(0.15, gt=0, description="cylinder radius, m")
    size: tuple[float, float, float] = Field((0.3, 0.3, 0.5), description="box length, width, height")
    height: float = Field(0.8, gt=0, description="cylinder height, m")
    channel: int = Field(0, ge=0)


# --------------------------------------------------------------------------- water and atmosphere


class WaterPool(_Strict):
    start: float = Field(..., ge=0)
    end: float = Field(..., gt=0)
    depth: float = Field(0.03, gt=0, description="depth over the lowest floor point of the pool, m")
    channel: int = Field(0, ge=0)


Species = Literal["CH4", "CO", "H2S", "O2"]


class GasSource(_Strict):
    """A leak: concentration adds ``peak`` (CH4 %LEL, CO/H2S ppm, O2 %vol; O2 negative = depletion),
    falling off as a Gaussian of the distance along the trench with ``spread`` (m)."""

    species: Species
    at: float = Field(..., ge=0)
    peak: float
    spread: float = Field(3.0, gt=0)
    channel: int = Field(0, ge=0)


def _gas_background() -> dict[str, float]:
    return {"CH4": 0.0, "CO": 0.0, "H2S": 0.0, "O2": 20.9}


class GasSpec(_Strict):
    background: dict[Species, float] = Field(default_factory=_gas_background)  # type: ignore[arg-type]
    sources: list[GasSource] = Field(default_factory=list, max_length=MAX_FEATURES)


class HotSpot(_Strict):
    """A hot cable joint: temperature rises by ``peak_c`` at the spot, Gaussian with ``radius``."""

    at: float = Field(..., ge=0)
    side: Literal["left", "right"] = "left"
    height: float = Field(0.75, ge=0)
    peak_c: float = Field(40.0)
    radius: float = Field(0.4, gt=0)
    channel: int = Field(0, ge=0)


class TemperatureSpec(_Strict):
    ambient_c: float = 18.0
    gradient_c_per_m: float = Field(0.0, description="change of ambient temperature along the trench")
    hot_spots: list[HotSpot] = Field(default_factory=list, max_length=MAX_FEATURES)


class HumiditySpec(_Strict):
    ambient_percent: float = Field(70.0, ge=0, le=100)
    near_water_percent: float = Field(95.0, ge=0, le=100)
    water_reach: float = Field(3.0, gt=0, description="m from a pool over which humidity rises")


# --------------------------------------------------------------------------- the world


class World(_Strict):
    """A complete trench world."""

    name: str = "world"
    description: str = ""
    seed: int = Field(0, description="seed of the world's own random details (roughness, debris)")
    trench: TrenchLayout = Field(default_factory=TrenchLayout)
    floor: FloorSpec = Field(default_factory=FloorSpec)
    brackets: BracketSpec = Field(default_factory=BracketSpec)
    hanging_cables: list[HangingCable] = Field(default_factory=list, max_length=MAX_FEATURES)
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=MAX_FEATURES)
    dynamic_obstacles: list[DynamicObstacle] = Field(default_factory=list, max_length=MAX_DYNAMIC)
    water: list[WaterPool] = Field(default_factory=list, max_length=MAX_FEATURES)
    gas: GasSpec = Field(default_factory=GasSpec)
    temperature: TemperatureSpec = Field(default_factory=TemperatureSpec)
    humidity: HumiditySpec = Field(default_factory=HumiditySpec)
    start: tuple[float, float, float] = Field(
        (1.0, 0.0, 0.0), description="robot start: at (m), offset (m), heading relative to the trench (deg)"
    )

    # ------------------------------------------------------------------ derived geometry

    @property
    def main_length(self) -> float:
        return sum(section_length(s) for s in self.trench.sections)

    def channel_length(self, channel: int) -> float:
        if channel == 0:
            return self.main_length
        return self.trench.junctions[channel - 1].length

    def channel_width(self, channel: int) -> float:
        if channel == 0:
            return self.trench.width
        return self.trench.junctions[channel - 1].width

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_yaml())


def section_length(section: StraightSection | BendSection) -> float:
    if isinstance(section, StraightSection):
        return section.length
    return abs(math.radians(section.angle_deg)) * section.radius


# --------------------------------------------------------------------------- geometry checks


def check_geometry(world: World, source: str | None = None) -> None:
    """Impossible geometry -> :class:`ConfigError` with the key path of the first problem."""

    def fail(key: str, message: str) -> None:
        raise ConfigError(message, source=source, key_path=key)

    t = world.trench
    n_channels = 1 + len(t.junctions)
    main_len = world.main_length
    if main_len > MAX_CHANNEL_LENGTH_M:
        fail("trench.sections", f"the main trench is {main_len:g} m long: at most {MAX_CHANNEL_LENGTH_M:g} m")
    for i, sec in enumerate(t.sections):
        if isinstance(sec, BendSection):
            if sec.radius < t.width / 2:
                fail(f"trench.sections.{i}.radius", f"bend radius {sec.radius} m is less than half the width")
            if not 0 < abs(sec.angle_deg) <= 180:
                fail(f"trench.sections.{i}.angle_deg", "a bend turns by more than 0 and at most 180 deg")
    for i, j in enumerate(t.junctions):
        if not j.width / 2 <= j.at <= main_len - j.width / 2:
            fail(f"trench.junctions.{i}.at", f"branch opening at {j.at} m does not fit the {main_len:g} m trench")
    if len(t.junctions) > 1:
        for i, a in enumerate(t.junctions):
            for k, other in enumerate(t.junctions[i + 1 :], start=i + 1):
                if a.side == other.side and abs(a.at - other.at) < (a.width + other.width) / 2 + 0.2:
                    fail(f"trench.junctions.{k}.at", f"branch overlaps junction {i} on the same side")

    def check_channel(key: str, channel: int) -> bool:
        if channel >= n_channels:
            fail(f"{key}.channel", f"no channel {channel} (this world has {n_channels})")
        return True

    def check_at(key: str, channel: int, at: float) -> None:
        check_channel(key, channel)
        length = world.channel_length(channel)
        if at > length:
            fail(f"{key}.at", f"{at} m is past the end of channel {channel} ({length:g} m)")

    def check_offset(key: str, channel: int, offset: float, half_extent: float = 0.0) -> None:
        half = world.channel_width(channel) / 2
        if abs(offset) + half_extent > half + 1e-9:
            fail(f"{key}.offset", f"offset {offset} m (half extent {half_extent:g}) is outside the {2 * half:g} m wide channel")

    br = world.brackets
    if br.enabled:
        for c in br.channels:
            if c >= n_channels:
                fail("brackets.channels", f"no channel {c} (this world has {n_channels})")
            if br.depth >= world.channel_width(c) / 2:
                fail("brackets.depth", f"a {br.depth} m arm reaches past the centre of the {world.channel_width(c)} m channel")
        for i, h in enumerate(br.heights):
            if not 0 < h < t.depth:
                fail(f"brackets.heights.{i}", f"bracket at {h} m is outside the trench (floor 0, cover {t.depth} m)")
        if br.start > main_len:
            fail("brackets.start", f"first bracket at {br.start} m is past the end of the trench")
        if br.cables_per_arm * br.cable_diameter > br.depth:
            fail("brackets.cables_per_arm", f"{br.cables_per_arm} cables of {br.cable_diameter} m do not fit on a {br.depth} m arm")
        sides = 2 if br.sides == "both" else 1
        arms = sum(max(0.0, world.channel_length(c) - br.start) / br.spacing + 1 for c in br.channels if c < n_channels)
        arms *= len(br.heights) * sides
        if arms > MAX_BRACKET_ARMS:
            fail("brackets.spacing", f"{arms:.0f} bracket arms at {br.spacing:g} m spacing: at most "
                                     f"{MAX_BRACKET_ARMS} (a wider spacing, fewer heights or channels)")

    located: list[tuple[str, list[Slope] | list[Step] | list[Pit] | list[Bump]]] = [
        ("floor.slopes", world.floor.slopes),
        ("floor.steps", world.floor.steps),
        ("floor.pits", world.floor.pits),
        ("floor.bumps", world.floor.bumps),
    ]
    for section_name, features in located:
        for i, feature in enumerate(features):
            check_at(f"{section_name}.{i}", feature.channel, feature.at)
            if isinstance(feature, Pit | Bump):
                check_offset(f"{section_name}.{i}", feature.channel, feature.offset)
    for i, s in enumerate(world.floor.slopes):
        if s.at + s.length > world.channel_length(s.channel) + 1e-9:
            fail(f"floor.slopes.{i}.length", "the slope runs past the end of its channel")
    spans: list[tuple[str, list[SandPatch] | list[WaterPool]]] = [("floor.sand", world.floor.sand), ("water", world.water)]
    for name, patches in spans:
        for i, patch in enumerate(patches):
            check_channel(f"{name}.{i}", patch.channel)
            if patch.end <= patch.start:
                fail(f"{name}.{i}.end", f"end {patch.end} m is not after start {patch.start} m")
            if patch.end > world.channel_length(patch.channel) + 1e-9:
                fail(f"{name}.{i}.end", "past the end of its channel")

    for i, cable in enumerate(world.hanging_cables):
        key = f"hanging_cables.{i}"
        check_at(key, cable.channel, cable.at)
        if cable.height + cable.sag > t.depth:
            fail(f"{key}.height", "the cable would hang above the trench cover")
        if cable.direction == "along":
            check_offset(key, cable.channel, cable.offset, cable.diameter / 2)

    stones = sum(ob.count for ob in world.obstacles if isinstance(ob, DebrisObstacle))
    if stones > MAX_DEBRIS_STONES:
        fail("obstacles", f"{stones} debris stones in all: at most {MAX_DEBRIS_STONES}")
    for i, ob in enumerate(world.obstacles):
        key = f"obstacles.{i}"
        check_at(key, ob.channel, ob.at)
        if isinstance(ob, BoxObstacle):
            if min(ob.size) <= 0:
                fail(f"{key}.size", "box sides must be positive")
            check_offset(key, ob.channel, ob.offset, 0.0)
            if ob.size[2] > t.depth:
                fail(f"{key}.size", "box is higher than the trench")
        elif isinstance(ob, CylinderObstacle):
            check_offset(key, ob.channel, ob.offset, ob.radius)
        elif isinstance(ob, PipeObstacle | DebrisObstacle):
            check_offset(key, ob.channel, ob.offset, 0.0)

    for i, dyn in enumerate(world.dynamic_obstacles):
        key = f"dynamic_obstacles.{i}"
        check_at(key, dyn.channel, dyn.at)
        check_offset(key, dyn.channel, dyn.offset)
        if dyn.motion == "keyframes":
            if not dyn.keyframes:
                fail(f"{key}.keyframes", "motion 'keyframes' needs at least one keyframe")
            for k, kf in enumerate(dyn.keyframes):
                check_at(f"{key}.keyframes.{k}", dyn.channel, kf.at)
                check_offset(f"{key}.keyframes.{k}", dyn.channel, kf.offset)
            times = [kf.t for kf in dyn.keyframes]
            if times != sorted(times):
                fail(f"{key}.keyframes", "keyframe times must increase")

    for i, src in enumerate(world.gas.sources):
        check_at(f"gas.sources.{i}", src.channel, src.at)
    for i, hot in enumerate(world.temperature.hot_spots):
        check_at(f"temperature.hot_spots.{i}", hot.channel, hot.at)
        if hot.height > t.depth:
            fail(f"temperature.hot_spots.{i}.height", "hot spot above the trench cover")

    at, offset, _ = world.start
    if at > main_len:
        fail("start", f"start at {at} m is past the end of the {main_len:g} m trench")
    if abs(offset) > t.width / 2:
        fail("start", f"start offset {offset} m is outside the trench")


# --------------------------------------------------------------------------- loading


def builtin_world_dir() -> Path:
    return Path(str(importlib.resources.files("trenchbot.sim"))) / "worlds"


def builtin_worlds() -> dict[str, Path]:
    folder = builtin_world_dir()
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))} if folder.is_dir() else {}


def world_from_dict(data: Any, source: str | None = None) -> World:
    """Validate a mapping into a :class:`World` (structure, then geometry)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a world must be a mapping, got {type(data).__name__}", source=source)
    try:
        world = World.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc), source=source) from None
    check_geometry(world, source)
    return world


def load_world(ref: str | Path | World) -> World:
    """A world from a YAML file path or a built-in world name (``straight-30``...)."""
    if isinstance(ref, World):
        check_geometry(ref)
        return ref
    path = Path(ref)
    if not path.is_file():
        known = builtin_worlds()
        if str(ref) in known:
            path = known[str(ref)]
        else:
            names = ", ".join(known) or "none"
            raise ConfigError(f"no world file or built-in world named {str(ref)!r} (built-in: {names})", source=str(ref))
    data = read_yaml_document(path)
    return world_from_dict(data if data is not None else {}, source=str(path))
