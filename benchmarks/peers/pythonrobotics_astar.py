"""A* as PythonRobotics writes it (AtsushiSakai/PythonRobotics, PathPlanning/AStar/a_star.py), re-typed.

Faithful to its algorithm, for timing: nodes are small objects, the open and closed sets are dicts
keyed by grid index, every pop scans the whole open set for the lowest cost + heuristic (O(open)
per pop), the heuristic is the Euclidean distance (weight 1.0), the motion model is 8-connected
with costs 1 and sqrt(2), and ``verify_node`` checks only bounds and the target cell (so diagonal
moves may cut corners). Differences: the obstacle map comes from a boolean array instead of
obstacle point lists (the original builds it in O(cells x obstacles) at construction, outside
the timed query), coordinates are grid indices (resolution 1), and nothing is drawn.
"""

from __future__ import annotations

import math

import numpy as np


class PythonRoboticsAStar:
    class Node:
        def __init__(self, x: int, y: int, cost: float, parent_index: int) -> None:
            self.x = x
            self.y = y
            self.cost = cost
            self.parent_index = parent_index

    def __init__(self, blocked: np.ndarray) -> None:
        # obstacle_map[ix][iy] as in the original: x = column, y = row
        self.y_width, self.x_width = blocked.shape
        self.min_x = self.min_y = 0
        self.obstacle_map = blocked.T.tolist()
        self.motion = [[1, 0, 1], [0, 1, 1], [-1, 0, 1], [0, -1, 1],
                       [-1, -1, math.sqrt(2)], [-1, 1, math.sqrt(2)], [1, -1, math.sqrt(2)], [1, 1, math.sqrt(2)]]

    def planning(self, sx: int, sy: int, gx: int, gy: int) -> tuple[list[int], list[int], int]:
        """Path from (sx, sy) to (gx, gy) as x and y lists (goal first), and the expansions."""
        start_node = self.Node(sx, sy, 0.0, -1)
        goal_node = self.Node(gx, gy, 0.0, -1)
        open_set, closed_set = {}, {}
        open_set[self.calc_grid_index(start_node)] = start_node
        while True:
            if len(open_set) == 0:
                return [], [], len(closed_set)
            c_id = min(open_set, key=lambda o: open_set[o].cost + self.calc_heuristic(goal_node, open_set[o]))
            current = open_set[c_id]
            if current.x == goal_node.x and current.y == goal_node.y:
                goal_node.parent_index = current.parent_index
                goal_node.cost = current.cost
                break
            del open_set[c_id]
            closed_set[c_id] = current
            for i, _ in enumerate(self.motion):
                node = self.Node(current.x + self.motion[i][0], current.y + self.motion[i][1],
                                 current.cost + self.motion[i][2], c_id)
                n_id = self.calc_grid_index(node)
                if not self.verify_node(node):
                    continue
                if n_id in closed_set:
                    continue
                if n_id not in open_set:  # noqa: SIM114 - as the original
                    open_set[n_id] = node
                elif open_set[n_id].cost > node.cost:
                    open_set[n_id] = node
        rx, ry = self.calc_final_path(goal_node, closed_set)
        return rx, ry, len(closed_set)

    def calc_final_path(self, goal_node: Node, closed_set: dict[int, Node]) -> tuple[list[int], list[int]]:
        rx, ry = [goal_node.x], [goal_node.y]
        parent_index = goal_node.parent_index
        while parent_index != -1:
            n = closed_set[parent_index]
            rx.append(n.x)
            ry.append(n.y)
            parent_index = n.parent_index
        return rx, ry

    @staticmethod
    def calc_heuristic(n1: Node, n2: Node) -> float:
        w = 1.0
        return w * math.hypot(n1.x - n2.x, n1.y - n2.y)

    def calc_grid_index(self, node: Node) -> int:
        return (node.y - self.min_y) * self.x_width + (node.x - self.min_x)

    def verify_node(self, node: Node) -> bool:
        if node.x < self.min_x or node.y < self.min_y:
            return False
        if node.x >= self.x_width or node.y >= self.y_width:
            return False
        return not self.obstacle_map[node.x][node.y]
