"""path2d as the shared DAgger code sees it."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from common.human import Controls, Teaching
from common.task import Task
from path2d.env import Path2DEnv
from path2d.expert import APFExpert
from path2d.layout import WORLD_SIZE, Layout
from path2d.model import build_policy

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def make_expert(env: Path2DEnv, **kwargs: Any) -> APFExpert:
    """The APF expert for `env`'s speed and robot size; it reads the layout off each state's info."""
    return APFExpert(env.layout, max_speed=env.max_speed, robot_radius=env.robot_radius, **kwargs)


# Arrow keys or WASD: the direction of the velocity; y points down, as in the world.
DIRECTIONS = {"right": (1, 0), "left": (-1, 0), "down": (0, 1), "up": (0, -1)}
DIRECTIONS |= {"d": (1, 0), "a": (-1, 0), "s": (0, 1), "w": (0, -1)}
# From +x towards +y, in eighths of a turn (y down, so "down" is +y).
EIGHT_WAYS = (
    {"right"},
    {"right", "down"},
    {"down"},
    {"left", "down"},
    {"left"},
    {"left", "up"},
    {"up"},
    {"right", "up"},
)


def steer(controls: Controls, info: dict[str, Any], bound: np.ndarray) -> np.ndarray:
    """Full speed in the direction of the keys held, or towards the mouse while a button is held."""
    speed = float(bound[0])
    if controls.dragging and controls.pointer is not None:
        move = np.array(controls.pointer) * WORLD_SIZE - info["robot"]
        gap = float(np.linalg.norm(move))
        return move * min(1.0, speed / gap) if gap > 0 else np.zeros(2)  # slower within a step of it
    move = np.sum([DIRECTIONS[key] for key in controls.held if key in DIRECTIONS] or [(0, 0)], axis=0)
    norm = float(np.linalg.norm(move))
    return move / norm * speed if norm else np.zeros(2)


def keys_for(action: np.ndarray, controls: Controls, bound: np.ndarray) -> tuple[set[str], set[str]]:
    """The arrow keys of the one of eight directions nearest to `action`; none for a near standstill."""
    if np.linalg.norm(action) < 0.25 * float(bound[0]):
        return set(), set()
    eighth = round(float(np.arctan2(action[1], action[0])) / (np.pi / 4)) % 8
    return set(EIGHT_WAYS[eighth]), set()


TEACHING = Teaching(
    env_kwargs={},
    steer=steer,
    keys_for=keys_for,
    keys_help=("hold space: take over", "arrows or WASD: steer", "or hold a mouse button:", "  drive to the pointer"),
)


def draw_world(ax: Axes) -> float:
    """The report's fixed layout: its squares and border as outlines, its goal as a black dot."""
    from matplotlib.patches import Rectangle  # only the benchmark draws

    layout = Layout()
    for x, y, w, h in layout.solids():
        ax.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor="tab:blue"))
    ax.plot(*layout.goal, marker="o", color="k", ms=8)
    return layout.world_size


TASK = Task(
    name="path2d",
    env_id="Path2D-v0",
    make_env=Path2DEnv,
    make_expert=make_expert,
    make_policy=build_policy,
    final_error=lambda info: info["distance"],
    error_series=lambda info: {"distance to goal": info["distance"]},
    success_distance=10.0,
    training="path2d.dagger_path2d",
    teaching=TEACHING,
    position="robot",
    draw_world=draw_world,
)
