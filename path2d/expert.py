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
  from a grid search run once per layout, path2d/geodesic.py) instead of the straight line:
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

import numpy as np

from path2d.env import Layout, closest_point
from path2d.geodesic import GRID_CELL, geodesic_field

FORMULAS = ("robust", "report")


class APFExpert:
    """Potential-field controller reading the true robot, goal and obstacle positions.

    Args:
        layout: the walls, obstacles and goal of a state whose info carries no "layout"; an env's
            info always does, so one expert follows every world of a random layout.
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
        grid: float = GRID_CELL,
    ) -> None:
        if formula not in FORMULAS:
            raise ValueError(f"formula must be one of {FORMULAS}, got {formula!r}")
        self.layout = layout
        self.kp1, self.kp2, self.obstacle_clip, self.d = kp1, kp2, obstacle_clip, d
        self.max_speed, self.robot_radius, self.formula, self.grid = max_speed, robot_radius, formula, grid

    def __call__(self, info: dict) -> np.ndarray:
        """The expert's velocity command at the state described by `info` (float32, shape (2,))."""
        robot = np.asarray(info["robot"], dtype=np.float64)
        goal = np.asarray(info["goal"], dtype=np.float64)
        layout = info.get("layout", self.layout)
        v = self._report(robot, goal, layout) if self.formula == "report" else self._robust(robot, layout)
        return _clip_norm(v, self.max_speed).astype(np.float32)

    def _report(self, robot: np.ndarray, goal: np.ndarray, layout: Layout) -> np.ndarray:
        v_goal = self.kp1 * (goal - robot)
        v_obst = np.zeros(2)
        for rect in layout.solids():
            offset = robot - closest_point(rect, robot)
            if np.linalg.norm(offset) < self.d:
                v_obst += self.kp2 * offset
        return v_goal + _clip_norm(v_obst, self.obstacle_clip)

    def _robust(self, robot: np.ndarray, layout: Layout) -> np.ndarray:
        dist, grad = self._geodesic(robot, layout)
        norm = np.linalg.norm(grad)
        v = -grad / norm * min(self.kp1 * dist, self.max_speed) if norm > 1e-9 else np.zeros(2)
        for rect in layout.solids():
            offset = robot - closest_point(rect, robot)
            length = float(np.linalg.norm(offset))
            gap = length - self.robot_radius
            if gap < self.d and length > 1e-9:
                normal = offset / length
                approach = -(v @ normal)
                if approach > 0:
                    v = v + min(1.0, ((self.d - gap) / self.d) ** 2) * approach * normal
        return v

    def _geodesic(self, p: np.ndarray, layout: Layout | None = None) -> tuple[float, np.ndarray]:
        """Geodesic distance at p in `layout` (default: the expert's) and its central-difference gradient."""
        field = geodesic_field(self.layout if layout is None else layout, self.robot_radius, self.grid)
        h = self.grid
        values = [field.at(p + offset) for offset in ((h, 0), (-h, 0), (0, h), (0, -h))]
        grad = np.array([values[0] - values[1], values[2] - values[3]]) / (2 * h)
        return field.at(p), grad


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v)
    return v * (limit / n) if n > limit else v
