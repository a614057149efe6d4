"""Trench scenes for the paper's Table 1 (three scenes, same size, same start and goal).

The paper does not give its maps (paper-notes.md). Two sources:

- :func:`sim_scenes` (the default): three simulated trench worlds (``trenchbot.sim``) with the same
  layout, a 1.2 m channel of 5.5 m, a 90 degree bend and 5.5 m more, cable brackets on both walls
  (the lowest arms, 0.3 m up, block the robot), and a seeded set of boxes, posts and debris heaps
  against alternating walls; their ground-truth occupancy grids (``sim.gtmap``, 5 cm) are the
  scenes. Start 1 m from the trench's start on the centre line, goal 1 m before its end.
- :func:`grid_scenes`: trench-like grids drawn here without the simulator: an 8 m x 8 m
map at 0.05 m, solid ground everywhere except the trench channels (1.2 m wide, the paper's
trench), with cable-bracket feet along both walls every metre and debris boxes on the floor. The
three layouts join the same start and goal by an L bend, an S bend and a small network of
junctions. Debris that would leave no passage from start to goal for a disc of radius ``passage``
(the robot's inscribed radius 0.15 m plus 0.1 m) is left out, so every scene is solvable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from trenchbot.core.messages import OccupancyGrid, Pose2D

SIZE_M = 8.0
RESOLUTION = 0.05
CHANNEL_WIDTH = 1.2
WALL = 0.4  # ground between the map edge and the outer trench wall
START = (1.0, 1.0)
GOAL = (7.0, 7.0)

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 (m)

_A, _B = WALL, WALL + CHANNEL_WIDTH  # bottom / left channel band
_MID0, _MID1 = 3.4, 3.4 + CHANNEL_WIDTH
_FAR0, _FAR1 = SIZE_M - WALL - CHANNEL_WIDTH, SIZE_M - WALL

LAYOUTS: dict[str, list[Rect]] = {
    "L-bend": [(_A, _A, _FAR1, _B), (_FAR0, _A, _FAR1, _FAR1)],
    "S-bend": [(_A, _A, _MID1, _B), (_MID0, _A, _MID1, _FAR1), (_MID0, _FAR0, _FAR1, _FAR1)],
    "junctions": [
        (_A, _A, _FAR1, _B),
        (_A, _A, _B, _FAR1),
        (_A, _FAR0, _FAR1, _FAR1),
        (_MID0, _A, _MID1, _FAR1),
        (_FAR0, 4.0, _FAR1, _FAR1),
        (_A, _MID0 + 0.3, _MID1, _MID1 + 0.3),
    ],
}


@dataclass(slots=True)
class Scene:
    name: str
    grid: OccupancyGrid
    start: Pose2D
    goal: Pose2D
    debris: list[Rect]


def _fill(data: np.ndarray, rect: Rect, value: int) -> None:
    x0, y0, x1, y1 = rect
    c0, c1 = round(x0 / RESOLUTION), round(x1 / RESOLUTION)
    r0, r1 = round(y0 / RESOLUTION), round(y1 / RESOLUTION)
    data[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = value


def _brackets(channel: Rect) -> list[Rect]:
    """Bracket feet: 0.10 m along the wall, 0.15 m into the channel, every 1 m on both walls."""
    x0, y0, x1, y1 = channel
    feet: list[Rect] = []
    along_x = (x1 - x0) >= (y1 - y0)
    if along_x:
        for x in np.arange(x0 + 0.5, x1 - 0.3, 1.0):
            feet.append((x, y0, x + 0.10, y0 + 0.15))
            feet.append((x, y1 - 0.15, x + 0.10, y1))
    else:
        for y in np.arange(y0 + 0.5, y1 - 0.3, 1.0):
            feet.append((x0, y, x0 + 0.15, y + 0.10))
            feet.append((x1 - 0.15, y, x1, y + 0.10))
    return feet


def _connected(data: np.ndarray, inscribed_radius: float) -> bool:
    from scipy.ndimage import distance_transform_edt, label

    occupied = data >= 65
    free = distance_transform_edt(~occupied) * RESOLUTION > inscribed_radius
    labels, _ = label(free, structure=np.ones((3, 3)))
    s = labels[int(START[1] / RESOLUTION), int(START[0] / RESOLUTION)]
    g = labels[int(GOAL[1] / RESOLUTION), int(GOAL[0] / RESOLUTION)]
    return bool(s and s == g)


def build_scene(name: str, seed: int = 0, *, debris: int = 6, passage: float = 0.25) -> Scene:
    """One seeded scene: ``name`` is a key of :data:`LAYOUTS`."""
    channels = LAYOUTS[name]
    n = round(SIZE_M / RESOLUTION)
    data = np.full((n, n), 100, dtype=np.int8)
    for rect in channels:
        _fill(data, rect, 0)
    for rect in channels:
        for foot in _brackets(rect):
            _fill(data, foot, 100)
    rng = np.random.default_rng([seed, sorted(LAYOUTS).index(name)])
    placed: list[Rect] = []
    for _ in range(debris * 20):
        if len(placed) >= debris:
            break
        x0, y0, x1, y1 = channels[int(rng.integers(len(channels)))]
        w, h = rng.uniform(0.1, 0.3, size=2)
        x = rng.uniform(x0 + 0.2, x1 - 0.2 - w)
        y = rng.uniform(y0 + 0.2, y1 - 0.2 - h)
        box = (float(x), float(y), float(x + w), float(y + h))
        near = min(np.hypot(x + w / 2 - p[0], y + h / 2 - p[1]) for p in (START, GOAL))
        if near < 0.8:
            continue
        trial = data.copy()
        _fill(trial, box, 100)
        if _connected(trial, passage):
            data = trial
            placed.append(box)
    grid = OccupancyGrid(RESOLUTION, Pose2D(0.0, 0.0, 0.0), data)
    return Scene(name, grid, Pose2D(*START), Pose2D(*GOAL), placed)


def grid_scenes(seed: int = 0) -> list[Scene]:
    """The three drawn grid scenes (L bend, S bend, junctions)."""
    return [build_scene(name, seed) for name in LAYOUTS]


SIM_KINDS = ("boxes", "posts", "debris")


def _sim_world(index: int, rng: np.random.Generator) -> object:
    from trenchbot.sim.world import (
        BendSection,
        BoxObstacle,
        BracketSpec,
        CylinderObstacle,
        DebrisObstacle,
        FloorSpec,
        Roughness,
        StraightSection,
        TrenchLayout,
        World,
    )

    half = CHANNEL_WIDTH / 2
    obstacles: list[object] = []
    ats = np.sort(rng.uniform(2.0, 11.0, 6))
    for i, at in enumerate(ats):
        side = 1.0 if i % 2 == 0 else -1.0
        kind = SIM_KINDS[(i + index) % 3]
        if kind == "boxes":
            width = float(rng.uniform(0.2, 0.35))
            obstacles.append(BoxObstacle(at=float(at), offset=side * (half - width / 2 - 0.02),
                                         size=(float(rng.uniform(0.2, 0.5)), width, 0.3)))
        elif kind == "posts":
            radius = float(rng.uniform(0.08, 0.15))
            obstacles.append(CylinderObstacle(at=float(at), offset=side * (half - radius - 0.03), radius=radius, height=0.4))
        else:
            radius = float(rng.uniform(0.12, 0.18))
            obstacles.append(DebrisObstacle(at=float(at), offset=side * (half - radius - 0.02), radius=radius,
                                            size=0.15, count=8))
    return World(
        name=f"table1-{index + 1}", seed=index,
        trench=TrenchLayout(width=CHANNEL_WIDTH, sections=[
            StraightSection(length=5.5), BendSection(angle_deg=90.0, radius=1.5), StraightSection(length=5.5)]),
        floor=FloorSpec(roughness=Roughness(amplitude=0.0)),
        brackets=BracketSpec(heights=[0.3, 0.6, 0.9], depth=0.2, spacing=1.0),
        obstacles=obstacles,
    )


def sim_scenes(seed: int = 0) -> list[Scene]:
    """Three simulated trench worlds, rasterised to ground-truth occupancy grids (see the module doc)."""
    from trenchbot.sim.gtmap import ground_truth_grid
    from trenchbot.sim.scene import build_scene as build_sim_scene

    rng = np.random.default_rng([seed, 0x7AB1E1])
    scenes = []
    for index in range(3):
        world = _sim_world(index, rng)
        sim = build_sim_scene(world)
        grid = ground_truth_grid(sim, RESOLUTION)
        length = sim.world.main_length
        start = sim.main.to_world(1.0, 0.0)
        goal = sim.main.to_world(length - 1.0, 0.0)
        debris = [(float(o.at), float(o.offset), 0.0, 0.0) for o in sim.world.obstacles]
        scenes.append(Scene(f"sim-{SIM_KINDS[index]}", grid, Pose2D(*start), Pose2D(*goal), debris))
    return scenes


def table1_scenes(seed: int = 0, source: str = "sim") -> list[Scene]:
    """The three scenes of Table 1: ``source`` is ``sim`` (simulated worlds) or ``grid`` (drawn here)."""
    if source == "grid":
        return grid_scenes(seed)
    if source == "sim":
        try:
            import trenchbot.sim.gtmap
            import trenchbot.sim.scene  # noqa: F401
        except Exception as exc:  # the simulator is another package: say why and how to go on
            from trenchbot.core.errors import ConfigError

            raise ConfigError(f"simulated scenes unavailable ({type(exc).__name__}: {exc}); "
                              "use --scenes grid") from None
        return sim_scenes(seed)
    raise ValueError(f"unknown scene source {source!r} (sim | grid)")
