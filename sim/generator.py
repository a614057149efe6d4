"""Random trench worlds from a seed (``trenchbot world generate``). Same options -> same world.

The generator keeps a generated world drivable along its centre line by a 0.30 m wide robot:
obstacles stand against a wall (at most one per cross-section), low cables droop *along* a wall,
cables *across* the channel hang above the robot's top but below the cover (so the depth camera
sees them and the LIDAR plane does not), pipes across the floor are low enough to climb,
pits and bumps stay shallower than the robot's largest step, and slopes are well under 35 deg.

Every world it returns passes :func:`~trenchbot.sim.world.check_geometry`, for every option value
:class:`GeneratorOptions` accepts (lengths 5 to 200 m): a feature that does not fit is left out,
never placed past the end of its channel.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from trenchbot.core.errors import ConfigError
from trenchbot.core.plugin import format_validation_error
from trenchbot.sim.world import (
    BendSection,
    BoxObstacle,
    BracketSpec,
    Bump,
    CylinderObstacle,
    DebrisObstacle,
    DynamicObstacle,
    FloorSpec,
    GasSource,
    GasSpec,
    HangingCable,
    HotSpot,
    Junction,
    PipeObstacle,
    Pit,
    Roughness,
    SandPatch,
    Slope,
    StraightSection,
    TemperatureSpec,
    TrenchLayout,
    WaterPool,
    World,
    check_geometry,
    section_length,
)

#: the lengths ``trenchbot world generate`` accepts (m)
MIN_LENGTH_M = 5.0
MAX_LENGTH_M = 200.0


def _down(value: float) -> float:
    """``value`` rounded down to 0.01 (an end that must not pass the channel's end)."""
    return math.floor(value * 100.0) / 100.0


class GeneratorOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    seed: int = 0
    length: float = Field(40.0, ge=MIN_LENGTH_M, le=MAX_LENGTH_M, description="main trench length (m), 5-200")
    width: float = Field(1.2, ge=0.8, le=2.0)
    depth: float = Field(1.5, ge=0.8, le=3.0)
    bends: int = Field(0, ge=0, le=6)
    junctions: int = Field(0, ge=0, le=4)
    roughness: float = Field(0.01, ge=0.0, le=0.03, description="floor height standard deviation (m)")
    sand_fraction: float = Field(0.3, ge=0.0, le=1.0)
    obstacles_per_10m: float = Field(1.0, ge=0.0, le=5.0)
    hanging_per_10m: float = Field(0.5, ge=0.0, le=5.0)
    pits_per_10m: float = Field(1.0, ge=0.0, le=10.0)
    slopes: int = Field(1, ge=0, le=5, description="ramp pairs (up, then down again)")
    dynamic: int = Field(0, ge=0, le=5)
    water_pools: int = Field(1, ge=0, le=5)
    gas_sources: int = Field(2, ge=0, le=6)
    hot_spots: int = Field(1, ge=0, le=6)
    name: str | None = None


def generate_world(options: GeneratorOptions | dict[str, object] | None = None) -> World:
    if options is None:
        options = GeneratorOptions()
    elif isinstance(options, dict):
        try:
            options = GeneratorOptions.model_validate(options)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc), source="generator options") from None
    o = options
    rng = np.random.default_rng(np.random.SeedSequence([o.seed, 0x6E4E]))

    # ---- layout: straight runs separated by bends; bends use part of the length
    sections: list[StraightSection | BendSection] = []
    bends = []
    for _ in range(o.bends):
        angle = float(rng.choice([-1, 1]) * rng.uniform(30, 90))
        radius = float(rng.uniform(max(1.5, o.width), 3.0))
        bends.append(BendSection(angle_deg=round(angle, 1), radius=round(radius, 2)))
    bend_len = sum(section_length(b) for b in bends)
    straight_total = o.length - bend_len
    if straight_total < 4.0 * (o.bends + 1):
        raise ConfigError(f"{o.bends} bends do not fit in {o.length} m", key_path="bends")
    weights = rng.uniform(0.6, 1.4, o.bends + 1)
    runs = straight_total * weights / weights.sum()
    straight_spans: list[tuple[float, float]] = []
    s = 0.0
    for i, run in enumerate(runs):
        sections.append(StraightSection(length=round(float(run), 3)))
        straight_spans.append((s, s + float(run)))
        s += float(run)
        if i < len(bends):
            sections.append(bends[i])
            s += section_length(bends[i])
    # the last straight run absorbs the rounding, so that the trench is exactly ``length`` long
    last = sections[-1]
    assert isinstance(last, StraightSection)
    rest = sum(section_length(x) for x in sections[:-1])
    sections[-1] = StraightSection(length=o.length - rest)
    total = sum(section_length(x) for x in sections)

    def random_at(margin: float = 1.5) -> float:
        margin = min(margin, 0.45 * total)
        return float(rng.uniform(margin, total - margin))

    taken: list[tuple[float, float]] = [(0.0, 2.5)]  # keep the start clear

    def free_spot(half: float, margin: float = 2.5, tries: int = 60) -> float | None:
        """A centre ``at`` whose span [at - half, at + half] lies inside the trench and clear of the others."""
        lo = max(margin, half)
        if total - lo <= lo:
            return None
        for _ in range(tries):
            at = float(rng.uniform(lo, total - lo))
            if all(abs(at - c) > half + h for c, h in taken):
                taken.append((at, half))
                return at
        return None

    junctions: list[Junction] = []
    for _ in range(o.junctions):
        span = straight_spans[int(rng.integers(len(straight_spans)))]
        if span[1] - span[0] < 3.0:
            continue
        at = float(rng.uniform(span[0] + 1.2, span[1] - 1.2))
        if any(abs(at - j.at) < 2.0 for j in junctions):
            continue
        junctions.append(Junction(at=round(at, 2), side=str(rng.choice(["left", "right"])),
                                  length=round(float(rng.uniform(3, 8)), 2), width=round(float(rng.uniform(0.9, o.width)), 2)))
        taken.append((at, 1.0))

    # ---- floor
    floor = FloorSpec(roughness=Roughness(amplitude=o.roughness, correlation=0.3))
    for _ in range(o.slopes):
        angle = float(rng.uniform(6, 18))
        ramp = float(rng.uniform(1.0, 2.5))
        plateau = float(rng.uniform(1.0, 3.0))
        spot = free_spot((2 * ramp + plateau) / 2 + 0.5)
        if spot is None:
            continue
        at = spot
        start = at - (2 * ramp + plateau) / 2
        floor.slopes.append(Slope(at=round(start, 2), length=round(ramp, 2), angle_deg=round(angle, 1)))
        floor.slopes.append(Slope(at=round(start + ramp + plateau, 2), length=round(ramp, 2), angle_deg=round(-angle, 1)))
    if o.sand_fraction > 0:
        n = max(1, round(o.sand_fraction * total / 8))
        each = o.sand_fraction * total / n
        for _ in range(n):
            start = float(rng.uniform(1.0, max(1.01, total - each - 0.5)))
            floor.sand.append(SandPatch(start=round(start, 2), end=_down(min(total, start + each)),
                                        slip=round(float(rng.uniform(0.08, 0.25)), 3),
                                        roughness=round(float(rng.uniform(0.005, 0.02)), 4)))
    n_pits = rng.poisson(o.pits_per_10m * total / 10)
    half_w = o.width / 2
    for _ in range(n_pits):
        at = random_at(1.0)
        radius = float(rng.uniform(0.15, 0.4))
        offset = float(rng.uniform(-half_w + radius, half_w - radius))
        if rng.uniform() < 0.6:
            floor.pits.append(Pit(at=round(at, 2), offset=round(offset, 2), radius=round(radius, 2),
                                  depth=round(float(rng.uniform(0.02, 0.07)), 3)))
        else:
            floor.bumps.append(Bump(at=round(at, 2), offset=round(offset, 2), radius=round(radius, 2),
                                    height=round(float(rng.uniform(0.02, 0.06)), 3)))

    heights = [h for h in (0.3, 0.6, 0.9, 1.2) if h < o.depth - 0.15]
    brackets = BracketSpec(heights=heights, depth=0.2, spacing=round(float(rng.uniform(0.8, 1.5)), 2))

    # ---- obstacles against the walls, one per cross-section
    obstacles: list[BoxObstacle | CylinderObstacle | PipeObstacle | DebrisObstacle] = []
    n_obs = rng.poisson(o.obstacles_per_10m * total / 10)
    for _ in range(n_obs):
        kind = str(rng.choice(["box", "cylinder", "pipe", "debris"], p=[0.35, 0.2, 0.2, 0.25]))
        side = float(rng.choice([-1, 1]))
        if kind == "box":
            size = (float(rng.uniform(0.2, 0.5)), float(rng.uniform(0.15, 0.33)), float(rng.uniform(0.12, 0.26)))
            spot = free_spot(size[0] / 2 + 0.3)
            if spot is None:
                continue
            at = spot
            obstacles.append(BoxObstacle(at=round(at, 2), offset=round(side * (half_w - size[1] / 2 - 0.02), 3),
                                         size=tuple(round(v, 3) for v in size), yaw_deg=round(float(rng.uniform(-10, 10)), 1)))
        elif kind == "cylinder":
            radius = float(rng.uniform(0.06, 0.15))
            spot = free_spot(radius + 0.3)
            if spot is None:
                continue
            at = spot
            obstacles.append(CylinderObstacle(at=round(at, 2), offset=round(side * (half_w - radius - 0.03), 3),
                                              radius=round(radius, 3), height=round(float(rng.uniform(0.2, 0.27)), 3)))
        elif kind == "pipe":
            spot = free_spot(0.3)
            if spot is None:
                continue
            at = spot
            obstacles.append(PipeObstacle(at=round(at, 2), offset=0.0, diameter=round(float(rng.uniform(0.04, 0.08)), 3),
                                          length=round(o.width - 0.04, 3), yaw_deg=90.0))
        else:
            radius = float(rng.uniform(0.1, 0.2))
            spot = free_spot(radius + 0.3)
            if spot is None:
                continue
            at = spot
            obstacles.append(DebrisObstacle(at=round(at, 2), offset=round(side * (half_w - radius - 0.02), 3),
                                            radius=round(radius, 3), size=round(float(rng.uniform(0.04, 0.08)), 3),
                                            count=int(rng.integers(3, 9))))

    hanging: list[HangingCable] = []
    n_hang = rng.poisson(o.hanging_per_10m * total / 10)
    for _ in range(n_hang):
        spot = free_spot(0.6)
        if spot is None:
            continue
        at = spot
        if rng.uniform() < 0.5:
            height = round(float(rng.uniform(0.38, 0.7)), 3)
            sag = min(round(float(rng.uniform(0.05, 0.3)), 3), round(o.depth - height - 0.05, 3))
            hanging.append(HangingCable(at=round(at, 2), height=height, sag=max(0.0, sag), direction="across",
                                        diameter=round(float(rng.uniform(0.02, 0.05)), 3)))
        else:
            side = float(rng.choice([-1, 1]))
            offset = side * min(float(rng.uniform(0.38, half_w - 0.05)), half_w - 0.04)
            hanging.append(HangingCable(at=round(at, 2), height=round(float(rng.uniform(0.18, 0.32)), 3),
                                        sag=round(float(rng.uniform(0.03, 0.1)), 3), direction="along",
                                        span=round(float(rng.uniform(0.6, 1.5)), 2), offset=round(offset, 3),
                                        diameter=round(float(rng.uniform(0.02, 0.05)), 3)))

    dynamic = []
    for _ in range(o.dynamic):
        motion = str(rng.choice(["crossing", "along", "stop"]))
        at = random_at(4.0)
        speed = float(rng.uniform(0.15, 0.5))
        dyn = DynamicObstacle(type=str(rng.choice(["cylinder", "box"])), motion=motion, at=round(at, 2),
                              offset=0.0 if motion == "crossing" else round(float(rng.uniform(-0.3, 0.3)), 2),
                              speed=round(speed if motion == "crossing" else -speed, 3),
                              start_time=round(float(rng.uniform(0, 20)), 1),
                              stop_at=round(max(2.0, at - float(rng.uniform(1, 4))), 2),
                              stop_duration=round(float(rng.uniform(2, 10)), 1),
                              radius=0.12, size=(0.3, 0.25, 0.5), height=0.9)
        dynamic.append(dyn)

    water = []
    for _ in range(o.water_pools):
        length = float(rng.uniform(0.5, 2.0))
        spot = free_spot(length / 2 + 0.2, margin=2.0)
        if spot is None:
            continue
        at = spot
        water.append(WaterPool(start=round(at - length / 2, 2), end=round(at + length / 2, 2),
                               depth=round(float(rng.uniform(0.01, 0.05)), 3)))

    gas = GasSpec()
    species_ranges = {"CH4": (5, 30), "CO": (10, 80), "H2S": (2, 20), "O2": (-3, -0.5)}
    for _ in range(o.gas_sources):
        sp = str(rng.choice(list(species_ranges)))
        lo, hi = species_ranges[sp]
        gas.sources.append(GasSource(species=sp, at=round(random_at(1.0), 2), peak=round(float(rng.uniform(lo, hi)), 2),
                                     spread=round(float(rng.uniform(1.5, 6)), 2)))
    temperature = TemperatureSpec(ambient_c=round(float(rng.uniform(12, 24)), 1))
    for _ in range(o.hot_spots):
        temperature.hot_spots.append(HotSpot(at=round(random_at(1.0), 2), side=str(rng.choice(["left", "right"])),
                                             height=float(rng.choice(brackets.heights)) + 0.05,
                                             peak_c=round(float(rng.uniform(15, 60)), 1), radius=0.3))

    world = World(
        name=o.name or f"gen-{o.seed}-{int(o.length)}",
        description=f"generated: seed {o.seed}, {o.length:g} m, {o.bends} bends, {o.junctions} junctions, "
                    f"roughness {o.roughness} m, sand {o.sand_fraction:.0%}",
        seed=o.seed,
        trench=TrenchLayout(width=o.width, depth=o.depth, sections=sections, junctions=junctions),
        floor=floor,
        brackets=brackets,
        hanging_cables=hanging,
        obstacles=obstacles,
        dynamic_obstacles=dynamic,
        water=water,
        gas=gas,
        temperature=temperature,
        start=(1.0, 0.0, 0.0),
    )
    check_geometry(world, source="generated world")
    return world


__all__ = ["GeneratorOptions", "generate_world"]
