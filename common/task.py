"""What the shared DAgger code needs to know about a task."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from torch import nn

Expert = Callable[[dict[str, Any]], np.ndarray]
"""An expert maps the privileged state in an env's `info` to the action it would take."""


@dataclass(frozen=True)
class Task:
    """Builders and measurements of one task; every builder takes keyword arguments stored in checkpoints.

    Attributes:
        name: task name written into shards and checkpoints.
        make_env: env kwargs -> env whose observations are uint8 images (C, H, W).
        make_expert: (env, expert kwargs) -> expert.
        make_policy: policy kwargs -> torch module mapping images to actions.
        final_error: info of an episode's last step -> the task's error (e.g. distance to goal).
        error_series: info of one step -> named distances plotted against time in replay.
        success_distance: the error at or below which an episode succeeds, drawn on plots.
    """

    name: str
    make_env: Callable[..., gym.Env]
    make_expert: Callable[..., Expert]
    make_policy: Callable[..., nn.Module]
    final_error: Callable[[dict[str, Any]], float]
    error_series: Callable[[dict[str, Any]], dict[str, float]]
    success_distance: float
