"""Where the walls, obstacles and goal of a path2d world are, and how a random world is drawn.

Units are world pixels, (0, 0) at the top-left corner, y pointing down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A 200-pixel world keeps the report's distances meaningful: an obstacle (30) is 1.5 times the
# influence distance d = 20, and the success tolerance (10) is half the goal circle's radius.
WORLD_SIZE = 200.0
BORDER = 8.0
# Figure 1 of the report scaled from its 388-pixel image, with the middle square moved so that
# the gap between the first two is 2.6 robot diameters wide, not 1.3: (x, y, width, height).
DEFAULT_OBSTACLES = ((18.0, 18.0, 30.0, 30.0), (74.0, 66.0, 30.0, 30.0), (100.0, 140.0, 30.0, 30.0))
DEFAULT_GOAL = (162.0, 80.0)
GOAL_RADIUS = 20.0
LAYOUT_MODES = ("fixed", "random")
# A random layout: 1 to 4 squares, each 16 to 36 wide (the fixed squares are 30), anywhere inside
# the border, and a goal whose circle keeps one step (4) clear of every surface, so that in the
# image it never merges with a square.
RANDOM_OBSTACLE_COUNT = (1, 4)
RANDOM_OBSTACLE_SIZE = (16.0, 36.0)
GOAL_CLEARANCE = 4.0


@dataclass(frozen=True)
class Layout:
    """Where the walls, obstacles and goal are. Rectangles are (x, y, width, height)."""

    obstacles: tuple[tuple[float, float, float, float], ...] = DEFAULT_OBSTACLES
    goal: tuple[float, float] = DEFAULT_GOAL
    world_size: float = WORLD_SIZE
    border: float = BORDER

    def walls(self) -> tuple[tuple[float, float, float, float], ...]:
        """The border as four rectangles (top, bottom, left, right)."""
        s, b = self.world_size, self.border
        return ((0.0, 0.0, s, b), (0.0, s - b, s, b), (0.0, 0.0, b, s), (s - b, 0.0, b, s))

    def solids(self) -> tuple[tuple[float, float, float, float], ...]:
        """Everything the robot may not touch: walls then obstacles."""
        return self.walls() + tuple(self.obstacles)


def closest_point(rect: tuple[float, float, float, float], p: np.ndarray) -> np.ndarray:
    """The point of rectangle `rect` closest to `p` (p itself when inside)."""
    x, y, w, h = rect
    return np.array([min(max(p[0], x), x + w), min(max(p[1], y), y + h)])


def draw_random_layout(rng: np.random.Generator) -> tuple[Layout, int]:
    """Draw squares and a goal until the goal circle keeps clear of every surface.

    Returns:
        (the layout, how many drawn layouts were discarded on the way).
    """
    low, high = RANDOM_OBSTACLE_SIZE
    reach = GOAL_RADIUS + GOAL_CLEARANCE
    discarded = 0
    while True:
        n = int(rng.integers(RANDOM_OBSTACLE_COUNT[0], RANDOM_OBSTACLE_COUNT[1] + 1))
        sizes = rng.uniform(low, high, size=n)
        corners = rng.uniform(BORDER, WORLD_SIZE - BORDER - sizes[:, None], size=(n, 2))
        obstacles = tuple((x, y, s, s) for (x, y), s in zip(corners.tolist(), sizes.tolist(), strict=True))
        goal = rng.uniform(BORDER + reach, WORLD_SIZE - BORDER - reach, size=2)
        if all(np.linalg.norm(goal - closest_point(rect, goal)) >= reach for rect in obstacles):
            return Layout(obstacles, tuple(goal.tolist())), discarded
        discarded += 1
