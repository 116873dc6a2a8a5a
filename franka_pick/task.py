"""franka_pick as the shared DAgger code sees it."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from common.human import Controls, Teaching
from common.task import Task
from franka_pick.env import FrankaPickEnv
from franka_pick.expert import FSMExpert
from franka_pick.model import build_policy


def make_expert(env: FrankaPickEnv, **kwargs: Any) -> FSMExpert:
    """The FSM expert, with the env's success radius."""
    return FSMExpert(distance_threshold=env.distance_threshold, **kwargs)


def error_series(info: dict[str, Any]) -> dict[str, float]:
    """The two distances of the report's Figure 8: gripper to cube, and cube to goal."""
    return {
        "gripper to object": float(np.linalg.norm(np.asarray(info["ee"]) - np.asarray(info["object"]))),
        "object to goal": float(info["distance"]),
    }


# The end effector's direction per key, in the robot's frame: x away from the base, z up.
MOVES = {"w": (1, 0, 0), "s": (-1, 0, 0), "a": (0, 1, 0), "d": (0, -1, 0), "r": (0, 0, 1), "f": (0, 0, -1)}
MOVES |= {"up": MOVES["w"], "down": MOVES["s"], "left": MOVES["a"], "right": MOVES["d"]}
GRIPPER_KEY = "g"


def steer(controls: Controls, info: dict[str, Any], bound: np.ndarray) -> np.ndarray:
    """Full speed along the keys held; the gripper closed once G is pressed, open again at the next press."""
    move = np.sum([MOVES[key] for key in controls.held if key in MOVES] or [(0, 0, 0)], axis=0).astype(np.float64)
    norm = float(np.linalg.norm(move))
    gripper = -1.0 if GRIPPER_KEY in controls.toggled else 1.0
    return np.append(move / norm if norm else move, gripper)


def keys_for(action: np.ndarray, controls: Controls, bound: np.ndarray) -> tuple[set[str], set[str]]:
    """The move keys along `action`'s larger components, and G when the gripper is to change."""
    hold = {key for key in "wsadrf" if float(np.dot(MOVES[key], action[:3])) > 0.3}
    closed = GRIPPER_KEY in controls.toggled
    return hold, {GRIPPER_KEY} if (action[3] < 0) != closed else set()


TEACHING = Teaching(
    env_kwargs={"render_view": "overview", "render_size": 384},
    steer=steer,
    keys_for=keys_for,
    keys_help=(
        "hold space: take over",
        "W/S or up/down: x",
        "A/D or left/right: y",
        "R/F: up, down",
        "G: close / open the gripper",
    ),
)


def stock_env(image_size: int) -> gym.Env:
    """panda-gym's own PandaPickAndPlace-v3 with the Tiny renderer, its image made by render()."""
    import panda_gym  # noqa: F401  (registers the env; only the speed benchmark needs it)

    n = image_size
    return gym.make("PandaPickAndPlace-v3", render_mode="rgb_array", renderer="Tiny", render_width=n, render_height=n)


TASK = Task(
    name="franka_pick",
    make_env=FrankaPickEnv,
    make_expert=make_expert,
    make_policy=build_policy,
    final_error=lambda info: info["distance"],
    error_series=error_series,
    success_distance=0.05,
    training="franka_pick.dagger_franka",
    teaching=TEACHING,
    flags=("grasp",),
    speed_reference=stock_env,
)
