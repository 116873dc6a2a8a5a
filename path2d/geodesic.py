"""Shortest collision-free paths to the goal, over a grid of robot-centre positions.

One grid search per layout serves two users: the expert's goal term follows its path lengths, and
a random world is kept only where the robot's start has a path to the goal. The searches are
cached per (layout, robot radius, cell), so the expert reuses the one the env ran for its check.
"""

from __future__ import annotations

import functools
import heapq
from dataclasses import dataclass

import numpy as np

from path2d.layout import Layout

GRID_CELL = 2.0
# Moves closer than this to a surface cost more, so paths keep clear of faces where there is room.
KEEP_CLEAR = 10.0
# Room for the 50 validation worlds of a DAgger run and the newest collection worlds (90 kB each).
CACHE_SIZE = 128


@dataclass(frozen=True, eq=False)
class GeodesicField:
    """Path lengths to the goal on a grid; cell (i, j) is centred at ((j + 0.5) cell, (i + 0.5) cell).

    Attributes:
        distance: (rows, cols) path lengths, rows are y. Cells without a path hold the largest
            reachable length plus 50, so that the gradient near a surface points away from it.
        reachable: (rows, cols) bool, the cells from which a path leads to the goal.
        cell: cell size, world pixels.
    """

    distance: np.ndarray
    reachable: np.ndarray
    cell: float

    def at(self, p: np.ndarray) -> float:
        """Bilinearly interpolated path length at p."""
        field = self.distance
        u = np.clip(p / self.cell - 0.5, 0, np.array(field.shape[::-1]) - 1.001)
        i, j = int(u[1]), int(u[0])
        fy, fx = u[1] - i, u[0] - j
        top = field[i, j] * (1 - fx) + field[i, j + 1] * fx
        bottom = field[i + 1, j] * (1 - fx) + field[i + 1, j + 1] * fx
        return float(top * (1 - fy) + bottom * fy)

    def reaches(self, p: np.ndarray) -> bool:
        """Whether a path leads to the goal from the cell holding p."""
        return bool(self.reachable[int(p[1] // self.cell), int(p[0] // self.cell)])


@functools.lru_cache(maxsize=CACHE_SIZE)
def geodesic_field(layout: Layout, robot_radius: float, cell: float) -> GeodesicField:
    """Shortest-path lengths from every grid cell to the goal (Dijkstra from the goal's cells).

    Moves to the 16 cells around a cell (8 neighbours and 8 knight's moves, which keeps the
    directions within a few degrees of the true shortest path) cost their length, times up to 5
    where the gap to the nearest surface is below KEEP_CLEAR. A cell is free when a robot
    centred there touches nothing.

    Args:
        layout: walls, obstacles and goal.
        robot_radius: radius of the robot.
        cell: grid cell size, world pixels.

    Returns:
        The field, cached per argument tuple and read-only.
    """
    n = int(np.ceil(layout.world_size / cell))
    centres = (np.arange(n) + 0.5) * cell
    xs, ys = np.meshgrid(centres, centres)
    gap = _surface_gap(layout, xs, ys) - robot_radius
    # Nested lists: the search reads them cell by cell, which takes half the time numpy arrays do.
    free = (gap > 0).tolist()
    weight = (1.0 + 4.0 * np.clip(1.0 - gap / KEEP_CLEAR, 0.0, 1.0)).tolist()
    dist = [[np.inf] * n for _ in range(n)]
    goal = np.asarray(layout.goal)
    heap: list[tuple[float, int, int]] = []
    gi, gj = int(goal[1] // cell), int(goal[0] // cell)
    for i in range(max(gi - 1, 0), min(gi + 2, n)):
        for j in range(max(gj - 1, 0), min(gj + 2, n)):
            if free[i][j]:
                dist[i][j] = float(np.hypot(centres[j] - goal[0], centres[i] - goal[1]))
                heapq.heappush(heap, (dist[i][j], i, j))
    while heap:
        du, i, j = heapq.heappop(heap)
        if du > dist[i][j]:
            continue
        for di, dj, length, via in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < n and 0 <= b < n and free[a][b] and all(free[i + vi][j + vj] for vi, vj in via):
                nd = du + cell * length * 0.5 * (weight[i][j] + weight[a][b])
                if nd < dist[a][b]:
                    dist[a][b] = nd
                    heapq.heappush(heap, (nd, a, b))
    distance = np.array(dist)
    reachable = np.isfinite(distance)
    distance[~reachable] = distance[reachable].max() + 50.0 if reachable.any() else 0.0
    distance.flags.writeable = reachable.flags.writeable = False  # shared by every caller of the cache
    return GeodesicField(distance, reachable, cell)


def _surface_gap(layout: Layout, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The distance from each point (xs, ys) to the nearest wall or obstacle."""
    gap = np.full(xs.shape, np.inf)
    for x, y, w, h in layout.solids():
        dx = np.maximum(np.maximum(x - xs, 0), xs - (x + w))
        dy = np.maximum(np.maximum(y - ys, 0), ys - (y + h))
        gap = np.minimum(gap, np.hypot(dx, dy))
    return gap


def _moves() -> list[tuple[int, int, float, tuple[tuple[int, int], ...]]]:
    """Grid moves (di, dj, length in cells, cells a knight's move passes over)."""
    moves = []
    for di in range(-2, 3):
        for dj in range(-2, 3):
            if (di or dj) and np.gcd(di, dj) == 1:
                if abs(di) == 2:
                    via = ((di // 2, 0), (di // 2, dj))
                elif abs(dj) == 2:
                    via = ((0, dj // 2), (di, dj // 2))
                else:
                    via = ()
                moves.append((di, dj, float(np.hypot(di, dj)), via))
    return moves


_MOVES = _moves()
