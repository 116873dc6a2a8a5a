"""The privileged expert: artificial potential fields (APF) on the true state.

Units are the env's: world pixels, one time unit per step, so a velocity is world pixels per
step. The report's field is

    v_goal = kp1 (goal - robot)
    v_obst = clip( sum_{i in S} kp2 (robot - obstacle_i), obstacle_clip ),  S = {i : |robot - obstacle_i| < d}

with obstacle_i the obstacle's (or wall's) point closest to the robot and v = v_goal + v_obst.
`formula="report"` computes exactly that. Measured on the fixed layout it is not reliable:
the repulsion vanishes as the robot nears the surface (|robot - obstacle_i| -> 0), so the goal
pull drives it into faces. The default `formula="robust"` keeps the same terms with four changes:
distances are measured from the robot's edge, the repulsion grows as the gap closes
(kp2 (d - gap) along the surface normal), the goal pull is capped at the robot's top speed, and
a tangential term slides the robot along a face towards the side of the goal, which removes the
local minima in front of obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from path2d.env import Layout, closest_point

FORMULAS = ("robust", "report")


@dataclass(frozen=True)
class APFExpert:
    """Potential-field controller reading the true robot, goal and obstacle positions.

    Args:
        layout: the world's walls, obstacles and goal.
        kp1: goal gain (1/step).
        kp2: obstacle gain (1/step).
        obstacle_clip: largest norm of the summed obstacle term (world pixels per step).
        d: influence distance of an obstacle (world pixels).
        max_speed: speed cap of the env; the robust goal pull is capped to it.
        robot_radius: used by the robust field to measure gaps from the robot's edge.
        tangential_gain: weight of the sliding term, relative to max_speed (robust only).
        formula: "robust" (default) or "report" (exactly the report's field).
    """

    layout: Layout
    kp1: float = 1.0
    kp2: float = 2.0
    obstacle_clip: float = 150.0
    d: float = 20.0
    max_speed: float = 4.0
    robot_radius: float = 6.0
    tangential_gain: float = 1.0
    formula: str = "robust"

    def __post_init__(self) -> None:
        if self.formula not in FORMULAS:
            raise ValueError(f"formula must be one of {FORMULAS}, got {self.formula!r}")

    def __call__(self, info: dict) -> np.ndarray:
        """The expert's velocity command at the state described by `info` (float32, shape (2,))."""
        robot = np.asarray(info["robot"], dtype=np.float64)
        goal = np.asarray(info["goal"], dtype=np.float64)
        if self.formula == "report":
            v = self._report(robot, goal)
        else:
            v = self._robust(robot, goal)
        speed = np.linalg.norm(v)
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        return v.astype(np.float32)

    def _report(self, robot: np.ndarray, goal: np.ndarray) -> np.ndarray:
        v_goal = self.kp1 * (goal - robot)
        v_obst = np.zeros(2)
        for rect in self.layout.solids():
            offset = robot - closest_point(rect, robot)
            if np.linalg.norm(offset) < self.d:
                v_obst += self.kp2 * offset
        return v_goal + _clip_norm(v_obst, self.obstacle_clip)

    def _robust(self, robot: np.ndarray, goal: np.ndarray) -> np.ndarray:
        v_goal = _clip_norm(self.kp1 * (goal - robot), self.max_speed)
        v_obst = np.zeros(2)
        v_slide = np.zeros(2)
        for rect in self.layout.solids():
            offset = robot - closest_point(rect, robot)
            dist = float(np.linalg.norm(offset))
            gap = dist - self.robot_radius
            if gap >= self.d or dist < 1e-9:
                continue
            normal = offset / dist
            closeness = (self.d - gap) / self.d
            v_obst += self.kp2 * (self.d - gap) * normal
            tangent = _slide_direction(rect, robot, normal, goal)
            v_slide += self.tangential_gain * self.max_speed * closeness * tangent
        return v_goal + _clip_norm(v_obst, self.obstacle_clip) + v_slide


def _slide_direction(rect: tuple[float, float, float, float], robot: np.ndarray, normal: np.ndarray,
                     goal: np.ndarray) -> np.ndarray:
    """The tangent along which to slide past `rect`: towards the corner of the shorter detour.

    Choosing by the goal's side alone chatters when the goal is straight behind a face (each
    step flips the side); the detour length instead shrinks as the robot moves its way, so the
    choice is stable.
    """
    tangent = np.array([-normal[1], normal[0]])
    x, y, w, h = rect
    corners = np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]])
    along = (corners - robot) @ tangent
    best = {}
    for sign in (1.0, -1.0):
        ahead = corners[sign * along > 1e-9]
        if len(ahead):
            best[sign] = min(np.linalg.norm(c - robot) + np.linalg.norm(goal - c) for c in ahead)
    if len(best) == 2 and best[1.0] != best[-1.0]:
        return tangent if best[1.0] < best[-1.0] else -tangent
    return tangent if tangent @ (goal - robot) >= 0 else -tangent


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v)
    return v * (limit / n) if n > limit else v
