"""The 2D path-planning world: a square arena, square obstacles, a goal circle, a robot.

Units: positions are in world pixels, (0, 0) at the top-left corner, y pointing down, the arena
`WORLD_SIZE` wide. One step is one time unit, so an action is a velocity in world pixels per
step; it is clipped to `max_speed`. The policy sees only the rendered grayscale image; the true
state, the layout included, travels in `info` for the expert.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from common.display import check_env_args
from common.image import to_grayscale
from path2d.geodesic import GRID_CELL, geodesic_field
from path2d.layout import GOAL_RADIUS, LAYOUT_MODES, Layout, closest_point, draw_random_layout

WHITE = (255, 255, 255)
BLUE = (0, 0, 255)
BLACK = (0, 0, 0)
RED = (255, 0, 0)


class Path2DEnv(gym.Env):
    """Omnidirectional robot that must reach a goal circle without touching anything.

    Args:
        image_size: side of the square observation image, in pixels.
        max_speed: largest speed, world pixels per step; actions are clipped to it.
        max_steps: steps before the episode is truncated.
        goal_tolerance: success when the robot centre is this close to the goal centre.
        robot_radius: radius of the robot's body, used for collisions and drawing.
        min_start_distance: starts are drawn at least this far from the goal.
        start_clearance: starts keep this gap between the robot's edge and every wall and
            obstacle (default: one step at top speed), so no episode begins already touching.
        render_mode: None, "rgb_array" or "human".
        layout_mode: "fixed" (the report's layout in every episode) or "random" (squares and goal
            drawn at every reset, redrawn until a path leads from the start to the goal); the
            current `Layout` is `self.layout` and `info["layout"]`.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(
        self,
        image_size: int = 64,
        max_speed: float = 4.0,
        max_steps: int = 200,
        goal_tolerance: float = 10.0,
        robot_radius: float = 6.0,
        min_start_distance: float = 30.0,
        start_clearance: float = 4.0,
        render_mode: str | None = None,
        layout_mode: str = "fixed",
    ) -> None:
        # pygame's SDL draws windows on X11 and on Wayland.
        check_env_args(self.metadata["render_modes"], render_mode, image_size, ("DISPLAY", "WAYLAND_DISPLAY"))
        if layout_mode not in LAYOUT_MODES:
            raise ValueError(f"layout_mode must be one of {LAYOUT_MODES}, got {layout_mode!r}")
        self.image_size = int(image_size)
        self.max_speed = float(max_speed)
        self.max_steps = int(max_steps)
        self.goal_tolerance = float(goal_tolerance)
        self.robot_radius = float(robot_radius)
        self.min_start_distance = float(min_start_distance)
        self.start_clearance = float(start_clearance)
        self.render_mode = render_mode
        self.layout_mode = layout_mode
        self.layout = Layout()
        self.observation_space = gym.spaces.Box(0, 255, (1, self.image_size, self.image_size), np.uint8)
        self.action_space = gym.spaces.Box(-self.max_speed, self.max_speed, (2,), np.float32)
        self._goal = np.array(self.layout.goal, dtype=np.float64)
        self._robot = np.zeros(2)
        self._heading = 0.0
        self._steps = 0
        self._redraws = 0
        self._canvas = None
        self._window = None
        self._clock = None

    # -- dynamics -----------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new episode.

        Args:
            seed: seeds the draws of the layout (when random) and the start.
            options: {"start": (x, y)} places the robot instead of drawing a start; it must not
                touch the world (in a random layout, the world drawn).

        Returns:
            (observation, info); info["layout_redraws"] counts the random worlds discarded.
        """
        super().reset(seed=seed)
        self._redraws = 0
        while True:
            if self.layout_mode == "random":
                self.layout, discarded = draw_random_layout(self.np_random)
                self._goal = np.array(self.layout.goal, dtype=np.float64)
                self._redraws += discarded
            if options and "start" in options:
                self._robot = np.asarray(options["start"], dtype=np.float64).copy()
                if self.collides(self._robot):
                    raise ValueError(f"start {tuple(self._robot)} collides with the world")
            else:
                self._robot = self._sample_start()
            # Every start of the fixed layout has a path; random squares may wall a start off.
            if self.layout_mode == "fixed" or self._reaches_goal(self._robot):
                break
            self._redraws += 1
        self._heading = float(self.np_random.uniform(-math.pi, math.pi))
        self._steps = 0
        return self._observation(), self._info()

    def step(self, action: np.ndarray):
        """Move the robot by the clipped velocity for one step.

        Returns:
            (observation, reward, terminated, truncated, info): reward is 1 on success, -1 on
            collision, else minus the distance progress lost (a shaping that DAgger ignores).
        """
        v = np.asarray(action, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"action must be finite, got {action!r}")
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        if speed > 1e-6:
            self._heading = math.atan2(v[1], v[0])
        before = self.distance_to_goal()
        self._robot = self._robot + v
        self._steps += 1
        collided = self.collides(self._robot)
        success = not collided and self.distance_to_goal() <= self.goal_tolerance
        terminated = collided or success
        truncated = not terminated and self._steps >= self.max_steps
        reward = 1.0 if success else -1.0 if collided else (before - self.distance_to_goal()) / self.max_speed
        info = self._info(collision=collided, success=success)
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), terminated, truncated, info

    def distance_to_goal(self) -> float:
        """Euclidean distance from the robot centre to the goal centre."""
        return float(np.linalg.norm(self._robot - self._goal))

    def collides(self, p: np.ndarray, margin: float = 0.0) -> bool:
        """Whether a robot centred at `p`, grown by `margin`, touches a wall or an obstacle."""
        reach = self.robot_radius + margin
        return any(np.linalg.norm(p - closest_point(r, p)) < reach for r in self.layout.solids())

    def _reaches_goal(self, p: np.ndarray) -> bool:
        """Whether a robot at p has a collision-free path to the goal, on the geodesic grid."""
        return geodesic_field(self.layout, self.robot_radius, GRID_CELL).reaches(p)

    def _sample_start(self) -> np.ndarray:
        lo = self.layout.border + self.robot_radius
        hi = self.layout.world_size - lo
        while True:  # rejection sampling: uniform over the free space
            p = self.np_random.uniform(lo, hi, size=2)
            if not self.collides(p, self.start_clearance) and np.linalg.norm(p - self._goal) >= self.min_start_distance:
                return p

    def _info(self, collision: bool = False, success: bool = False) -> dict[str, Any]:
        return {
            "robot": self._robot.copy(),
            "goal": self._goal.copy(),
            "obstacles": np.array(self.layout.obstacles, dtype=np.float64).reshape(-1, 4),
            "layout": self.layout,
            "layout_redraws": self._redraws,
            "distance": self.distance_to_goal(),
            "collision": collision,
            "success": success,
        }

    # -- drawing ------------------------------------------------------------------------------

    def _draw(self, size: int) -> np.ndarray:
        """Draw the world on a `size` x `size` canvas and return it as RGB (H, W, 3)."""
        import pygame

        self._draw_canvas(size)
        return pygame.surfarray.array3d(self._canvas).transpose(1, 0, 2)

    def _draw_canvas(self, size: int) -> None:
        import pygame

        if self._canvas is None or self._canvas.get_width() != size:
            self._canvas = pygame.Surface((size, size))
        k = size / self.layout.world_size
        canvas = self._canvas
        canvas.fill(WHITE)
        for x, y, w, h in self.layout.solids():
            canvas.fill(BLUE, pygame.Rect(round(x * k), round(y * k), max(1, round(w * k)), max(1, round(h * k))))
        pygame.draw.circle(canvas, BLACK, (self._goal * k).tolist(), GOAL_RADIUS * k)
        r = self.robot_radius * k
        c, s = math.cos(self._heading), math.sin(self._heading)
        centre = self._robot * k
        # An isosceles triangle whose apex points along the heading.
        tip = centre + 1.4 * r * np.array([c, s])
        back_l = centre + r * np.array([-c - s * 0.9, -s + c * 0.9])
        back_r = centre + r * np.array([-c + s * 0.9, -s - c * 0.9])
        pygame.draw.polygon(canvas, RED, [tip.tolist(), back_l.tolist(), back_r.tolist()])

    def _observation(self) -> np.ndarray:
        import pygame

        # Drawing at 4x and averaging down gives anti-aliased edges, so the image varies
        # smoothly with the robot's sub-pixel position.
        self._draw_canvas(4 * self.image_size)
        n = self.image_size
        small = pygame.transform.smoothscale(self._canvas, (n, n))
        return to_grayscale(pygame.surfarray.array3d(small).transpose(1, 0, 2))

    def render(self) -> np.ndarray | None:
        """rgb_array: a 256 x 256 RGB frame. human: draw it in a window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        frame = self._draw(256)
        if self.render_mode == "rgb_array":
            return frame
        import pygame

        if self._window is None:
            pygame.display.init()
            self._window = pygame.display.set_mode((256, 256))
            self._clock = pygame.time.Clock()
        pygame.surfarray.blit_array(self._window, frame.transpose(1, 0, 2))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None
