"""The privileged expert: artificial potential fields (APF) on the true state.

Units are the env's: world pixels, one time unit per step, so a velocity is world pixels per
step. The report's field is

    v_goal = kp1 (goal - robot)
    v_obst = clip( sum_{i in S} kp2 (robot - obstacle_i), obstacle_clip ),  S = {i : |robot - obstacle_i| < d}

with obstacle_i the obstacle's (or wall's) point closest to the robot and v = v_goal + v_obst.
`formula="report"` computes exactly that. Measured on the fixed layout it is not reliable
(README): the repulsion fades as the robot nears a surface (|robot - obstacle_i| -> 0), so the
goal pull drives it into faces, and where an obstacle stands between robot and goal the two
terms cancel (a local minimum). The default `formula="robust"` keeps the two terms and gains
with three changes:

- the goal term uses the geodesic distance D to the goal (shortest collision-free path length,
  from a grid search run once per layout) instead of the straight line:
  v_goal = kp1 D (-grad D), capped at top speed. Where the goal is in sight, D = |goal - robot|
  and -D grad D = goal - robot, the report's term; behind an obstacle it points round it, so the
  field has no local minimum;
- the obstacle term, for each surface closer than d (gap measured from the robot's edge),
  cancels the fraction ((d - gap) / d)^2 of the command's speed towards it: all of it at
  contact, little at the edge of its range. Unlike the report's push, which has to balance the
  goal pull, it only slows the robot near a face and never stalls it in a passage. kp2 and
  obstacle_clip belong to the report's push and are not used here.
"""

from __future__ import annotations

import heapq

import numpy as np

from path2d.env import Layout, closest_point

FORMULAS = ("robust", "report")


class APFExpert:
    """Potential-field controller reading the true robot, goal and obstacle positions.

    Args:
        layout: the world's walls, obstacles and goal.
        kp1: goal gain (1/step).
        kp2: obstacle gain (1/step; report formula only).
        obstacle_clip: largest norm of the summed obstacle term (world pixels per step; report only).
        d: influence distance of an obstacle (world pixels).
        max_speed: speed cap of the env; commands are clipped to it.
        robot_radius: the robot's radius, for gaps measured from its edge (robust only).
        formula: "robust" (default) or "report" (exactly the report's field).
        grid: cell size of the geodesic distance grid, world pixels (robust only).
    """

    def __init__(
        self,
        layout: Layout,
        kp1: float = 1.0,
        kp2: float = 2.0,
        obstacle_clip: float = 150.0,
        d: float = 20.0,
        max_speed: float = 4.0,
        robot_radius: float = 6.0,
        formula: str = "robust",
        grid: float = 2.0,
    ) -> None:
        if formula not in FORMULAS:
            raise ValueError(f"formula must be one of {FORMULAS}, got {formula!r}")
        self.layout = layout
        self.kp1, self.kp2, self.obstacle_clip, self.d = kp1, kp2, obstacle_clip, d
        self.max_speed, self.robot_radius, self.formula, self.grid = max_speed, robot_radius, formula, grid
        self._distance = geodesic_distance(layout, robot_radius, grid) if formula == "robust" else None

    def __call__(self, info: dict) -> np.ndarray:
        """The expert's velocity command at the state described by `info` (float32, shape (2,))."""
        robot = np.asarray(info["robot"], dtype=np.float64)
        goal = np.asarray(info["goal"], dtype=np.float64)
        v = self._report(robot, goal) if self.formula == "report" else self._robust(robot)
        return _clip_norm(v, self.max_speed).astype(np.float32)

    def _report(self, robot: np.ndarray, goal: np.ndarray) -> np.ndarray:
        v_goal = self.kp1 * (goal - robot)
        v_obst = np.zeros(2)
        for rect in self.layout.solids():
            offset = robot - closest_point(rect, robot)
            if np.linalg.norm(offset) < self.d:
                v_obst += self.kp2 * offset
        return v_goal + _clip_norm(v_obst, self.obstacle_clip)

    def _robust(self, robot: np.ndarray) -> np.ndarray:
        dist, grad = self._geodesic(robot)
        norm = np.linalg.norm(grad)
        v = -grad / norm * min(self.kp1 * dist, self.max_speed) if norm > 1e-9 else np.zeros(2)
        for rect in self.layout.solids():
            offset = robot - closest_point(rect, robot)
            length = float(np.linalg.norm(offset))
            gap = length - self.robot_radius
            if gap < self.d and length > 1e-9:
                normal = offset / length
                approach = -(v @ normal)
                if approach > 0:
                    v = v + min(1.0, ((self.d - gap) / self.d) ** 2) * approach * normal
        return v

    def _geodesic(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        """Bilinearly interpolated geodesic distance at p and its central-difference gradient."""
        h = self.grid
        values = [self._interpolate(p + offset) for offset in ((h, 0), (-h, 0), (0, h), (0, -h))]
        grad = np.array([values[0] - values[1], values[2] - values[3]]) / (2 * h)
        return self._interpolate(p), grad

    def _interpolate(self, p: np.ndarray) -> float:
        field = self._distance
        u = np.clip(p / self.grid - 0.5, 0, np.array(field.shape[::-1]) - 1.001)
        i, j = int(u[1]), int(u[0])
        fy, fx = u[1] - i, u[0] - j
        top = field[i, j] * (1 - fx) + field[i, j + 1] * fx
        bottom = field[i + 1, j] * (1 - fx) + field[i + 1, j + 1] * fx
        return float(top * (1 - fy) + bottom * fy)


def geodesic_distance(layout: Layout, robot_radius: float, cell: float, keep_clear: float = 10.0) -> np.ndarray:
    """Shortest-path length to the goal over a grid of robot-centre positions (rows are y).

    Moves to the 16 cells around a cell (8 neighbours and 8 knight's moves, which keeps the
    directions within a few degrees of the true shortest path) cost their length, times up to 5 where the gap to
    the nearest surface is below `keep_clear`, so paths keep clear of faces where there is room.
    Cells where the robot would collide hold the largest reachable distance plus 50, so that
    the gradient near a surface points away from it.

    Args:
        layout: walls, obstacles and goal.
        robot_radius: radius of the robot.
        cell: grid cell size, world pixels.
        keep_clear: gap below which moves cost more.

    Returns:
        (rows, cols) array of distances, cell (i, j) centred at ((j + 0.5) cell, (i + 0.5) cell).
    """
    n = int(np.ceil(layout.world_size / cell))
    centres = (np.arange(n) + 0.5) * cell
    xs, ys = np.meshgrid(centres, centres)
    gap = np.full((n, n), np.inf)
    for x, y, w, h in layout.solids():
        dx = np.maximum(np.maximum(x - xs, 0), xs - (x + w))
        dy = np.maximum(np.maximum(y - ys, 0), ys - (y + h))
        gap = np.minimum(gap, np.hypot(dx, dy) - robot_radius)
    free = gap > 0
    weight = 1.0 + 4.0 * np.clip(1.0 - gap / keep_clear, 0.0, 1.0)
    dist = np.full((n, n), np.inf)
    goal = np.asarray(layout.goal)
    heap: list[tuple[float, int, int]] = []
    gi, gj = int(goal[1] // cell), int(goal[0] // cell)
    for i in range(max(gi - 1, 0), min(gi + 2, n)):
        for j in range(max(gj - 1, 0), min(gj + 2, n)):
            if free[i, j]:
                dist[i, j] = float(np.hypot(centres[j] - goal[0], centres[i] - goal[1]))
                heapq.heappush(heap, (dist[i, j], i, j))
    while heap:
        du, i, j = heapq.heappop(heap)
        if du > dist[i, j]:
            continue
        for di, dj, length, via in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < n and 0 <= b < n and free[a, b] and all(free[i + vi, j + vj] for vi, vj in via):
                nd = du + cell * length * 0.5 * (weight[i, j] + weight[a, b])
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, a, b))
    reachable = np.isfinite(dist)
    dist[~reachable] = dist[reachable].max() + 50.0 if reachable.any() else 0.0
    return dist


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


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v)
    return v * (limit / n) if n > limit else v
