"""franka_pick as the shared DAgger code sees it."""

from __future__ import annotations

from typing import Any

import numpy as np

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


TASK = Task(
    name="franka_pick",
    make_env=FrankaPickEnv,
    make_expert=make_expert,
    make_policy=build_policy,
    final_error=lambda info: info["distance"],
    error_series=error_series,
    success_distance=0.05,
)
