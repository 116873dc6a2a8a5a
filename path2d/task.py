"""path2d as the shared DAgger code sees it."""

from __future__ import annotations

from typing import Any

from common.task import Task
from path2d.env import Path2DEnv
from path2d.expert import APFExpert
from path2d.model import build_policy


def make_expert(env: Path2DEnv, **kwargs: Any) -> APFExpert:
    """The APF expert for `env`'s speed and robot size; it reads the layout off each state's info."""
    return APFExpert(env.layout, max_speed=env.max_speed, robot_radius=env.robot_radius, **kwargs)


TASK = Task(
    name="path2d",
    make_env=Path2DEnv,
    make_expert=make_expert,
    make_policy=build_policy,
    final_error=lambda info: info["distance"],
    error_series=lambda info: {"distance to goal": info["distance"]},
    success_distance=10.0,
)
