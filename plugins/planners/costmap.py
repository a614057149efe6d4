"""A planning costmap from an occupancy grid, as Nav2's static + inflation layers build it.

Costs are Nav2's: 254 lethal (an occupied cell), 253 inscribed (the robot's centre there would put
its body on an obstacle: distance <= inscribed radius), then an exponential decay
``252 * exp(-cost_scaling_factor * (d - inscribed_radius))`` out to ``inflation_radius``, 0 beyond;
255 = no information (unknown cells, when they are kept apart). ``d`` is the distance between
cell centres, in metres. Planners treat cost >= 253 as blocked and may weight steps by the rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from trenchbot.core.messages import OccupancyGrid

LETHAL, INSCRIBED, MAX_NON_OBSTACLE, NO_INFORMATION, FREE = 254, 253, 252, 255, 0
UnknownPolicy = Literal["blocked", "lethal", "free"]


@dataclass(slots=True)
class Costmap:
    """``cost`` (uint8, rows x cols, same layout as the grid), ``occupied`` (the real obstacles),
    ``distance`` (metres from each cell centre to the nearest occupied cell centre)."""

    cost: np.ndarray
    occupied: np.ndarray
    distance: np.ndarray
    resolution: float
    inscribed_radius: float

    @property
    def blocked(self) -> np.ndarray:
        """Cells a planner may not enter: lethal, inscribed and (unless unknown is free) no-information."""
        return self.cost >= INSCRIBED

    def step_factor(self, weight: float) -> np.ndarray | None:
        """Per-cell multiplier of a step's cost, ``1 + weight * cost / 252``, or None when weight is 0."""
        if weight <= 0:
            return None
        return 1.0 + weight * np.minimum(self.cost, MAX_NON_OBSTACLE).astype(np.float64) / MAX_NON_OBSTACLE


def inflation_costs(distance: np.ndarray, inscribed_radius: float, inflation_radius: float,
                    cost_scaling_factor: float) -> np.ndarray:
    """Nav2 InflationLayer::computeCost over an array of distances (m)."""
    cost = np.zeros(distance.shape, dtype=np.uint8)
    inscribed_radius += 1e-9  # distances are multiples of the resolution: 3 * 0.05 must count as 0.15
    decay = (distance > inscribed_radius) & (distance <= inflation_radius + 1e-9)
    values = MAX_NON_OBSTACLE * np.exp(-cost_scaling_factor * (distance[decay] - inscribed_radius))
    cost[decay] = values.astype(np.uint8)
    cost[distance <= inscribed_radius] = INSCRIBED
    cost[distance == 0] = LETHAL
    return cost


def build_costmap(
    grid: OccupancyGrid,
    *,
    inscribed_radius: float,
    inflation_radius: float = 0.55,
    cost_scaling_factor: float = 3.0,
    occupied_threshold: int = 65,
    unknown: UnknownPolicy = "blocked",
    inflate: bool = True,
) -> Costmap:
    """Inflate the grid's obstacles by the robot's inscribed radius plus Nav2's exponential gradient.

    ``unknown``: ``blocked`` keeps unknown cells out of plans without inflating them (Nav2's
    NO_INFORMATION with allow_unknown false), ``lethal`` treats them as obstacles, ``free`` as free.
    """
    data = grid.data
    occupied = data >= occupied_threshold
    unknown_mask = data < 0
    if unknown == "lethal":
        occupied = occupied | unknown_mask
    res = float(grid.resolution)
    if occupied.any():
        from scipy.ndimage import distance_transform_edt

        distance = np.asarray(distance_transform_edt(~occupied), dtype=np.float64) * res
    else:
        distance = np.full(data.shape, np.inf)
    if inflate:
        cost = inflation_costs(distance, inscribed_radius, max(inflation_radius, inscribed_radius), cost_scaling_factor)
    else:
        cost = np.where(occupied, LETHAL, FREE).astype(np.uint8)
    if unknown == "blocked":
        cost = np.where(unknown_mask & (cost < INSCRIBED), NO_INFORMATION, cost).astype(np.uint8)
    return Costmap(cost, occupied, distance, res, inscribed_radius)

