"""The ground-truth occupancy grid of a world: what blocks the robot, in ROS map_server terms.

A cell is occupied (100) when it lies outside the trench walls, when any part of it is covered by
an obstacle whose height range overlaps (max_step, top_height] of the robot (brackets low enough
to hit the body, hanging cables below its top, boxes, pipes, stones too high to climb, moving
obstacles at time ``t`` if given), or when the floor there is not traversable (a height jump of
more than ``max_step`` to a neighbouring 5 cm cell, or a slope steeper than ``max_slope_deg``).
Everything else inside the trench is free (0). Obstacles are *not* inflated: planners do that.
"""

from __future__ import annotations

import math

import numpy as np
from trenchbot.core.messages import OccupancyGrid, Pose2D
from trenchbot.core.profile import RobotSpec
from trenchbot.sim.scene import Scene, points_in_rects


def untraversable(scene: Scene, robot: RobotSpec) -> np.ndarray:
    """Mask (raster grid) of floor cells the robot cannot drive onto: steps and too-steep slopes."""
    r = scene.raster
    h = r.height_filled
    inside = r.channel >= 0
    bad = np.zeros(h.shape, dtype=bool)
    for axis in (0, 1):
        diff = np.abs(np.diff(h, axis=axis))
        both = np.logical_and(np.take(inside, range(inside.shape[axis] - 1), axis=axis),
                              np.take(inside, range(1, inside.shape[axis]), axis=axis))
        jump = (diff > robot.max_step) & both
        if axis == 0:
            bad[:-1] |= jump
            bad[1:] |= jump
        else:
            bad[:, :-1] |= jump
            bad[:, 1:] |= jump
    gy, gx = np.gradient(h, r.resolution)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    bad |= (slope > robot.max_slope_deg) & inside & ~bad
    return bad & inside


def ground_truth_grid(scene: Scene, resolution: float = 0.05, *, t: float | None = None,
                      robot: RobotSpec | None = None, frame_id: str = "map") -> OccupancyGrid:
    robot = robot or RobotSpec()
    r = scene.raster
    ny, nx = r.height.shape
    x0 = r.origin[0] - r.resolution / 2
    y0 = r.origin[1] - r.resolution / 2
    width = nx * r.resolution
    height = ny * r.resolution
    cols = max(1, math.ceil(width / resolution))
    rows = max(1, math.ceil(height / resolution))
    cx = x0 + (np.arange(cols) + 0.5) * resolution
    cy = y0 + (np.arange(rows) + 0.5) * resolution
    gx, gy = np.meshgrid(cx, cy)
    occupied = np.zeros((rows, cols), dtype=bool)
    # walls: a cell is outside when its centre is, or (coarse cells) when any corner is
    offsets = [(0.0, 0.0)] + ([(dx, dy) for dx in (-0.45, 0.45) for dy in (-0.45, 0.45)] if resolution > r.resolution else [])
    for dx, dy in offsets:
        occupied |= r.sample(r.clearance, gx + dx * resolution, gy + dy * resolution) < 0
    # terrain the robot cannot drive onto (evaluated on the fine raster, any fine cell counts)
    bad = untraversable(scene, robot)
    if bad.any():
        rr, cc = np.nonzero(bad)
        px = r.origin[0] + cc * r.resolution
        py = r.origin[1] + rr * r.resolution
        ci = np.clip(((px - x0) / resolution).astype(int), 0, cols - 1)
        ri = np.clip(((py - y0) / resolution).astype(int), 0, rows - 1)
        occupied[ri, ci] = True
    # obstacles, inflated by half a cell so that thin ones (cables) mark every cell they touch
    rects = scene.blockers_at(t if t is not None else 0.0, robot.max_step, robot.top_height) if t is not None \
        else scene.blockers.blocking(robot.max_step, robot.top_height)
    for rect in rects:
        cxr, cyr, hl, hw, yaw = rect[:5]
        grown = np.array([[cxr, cyr, hl + resolution / 2, hw + resolution / 2, yaw, 0.0, 0.0]])
        ext = math.hypot(hl, hw) + resolution
        c0 = max(0, int((cxr - ext - x0) / resolution))
        c1 = min(cols - 1, int((cxr + ext - x0) / resolution) + 1)
        r0 = max(0, int((cyr - ext - y0) / resolution))
        r1 = min(rows - 1, int((cyr + ext - y0) / resolution) + 1)
        if c1 < c0 or r1 < r0:
            continue
        sub = points_in_rects(gx[r0 : r1 + 1, c0 : c1 + 1], gy[r0 : r1 + 1, c0 : c1 + 1], grown)
        occupied[r0 : r1 + 1, c0 : c1 + 1] |= sub
    data = np.where(occupied, 100, 0).astype(np.int8)
    return OccupancyGrid(resolution=resolution, origin=Pose2D(x0, y0, 0.0), data=data, frame_id=frame_id)
