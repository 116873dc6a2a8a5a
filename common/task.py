"""What the shared DAgger code needs to know about a task: the one seam between common/ and a task folder.

Adding a task means writing a folder like path2d/ whose task.py builds one `Task` record. The
shared code relies on this contract, which `tests/test_task_contract.py` checks for every task:

- `make_env(**env_kwargs)` returns a gymnasium env with `reset(seed=..., options=None) -> (obs,
  info)` and the 5-tuple `step`. It also accepts `render_mode` (None or "rgb_array"; "human" where
  a display exists). The observation space is a uint8 `Box` of shape (C, H, W), the action space
  a float `Box` of shape (A,). The same seed gives the same episode.
- `info`, from `reset` and from every `step`, carries the privileged state the expert reads, and:
  `info["success"]` (bool: the episode ended in success; `step` terminates then), optionally
  `info["collision"]` (bool: it ended in a failure), and every key that `final_error` and
  `error_series` read. Replay and the benchmarks name an episode's outcome from these keys:
  success, collision, else timeout.
- `make_expert(env, **expert_kwargs)` returns an `Expert`: a callable from `info` to an action
  inside the action space, a float array of shape (A,). It must be right on any state, including
  states the student drove to: that is what DAgger labels.
- `make_policy(**policy_kwargs)` returns a torch module mapping a uint8 image batch (B, C, H, W)
  to actions (B, A).
- Optionally, `teaching` (common.human.Teaching) says how a person steers the task with keys, for
  `--expert human`; and an expert with a `phase(info)` method returning an Enum gets D's samples
  counted per phase in the metrics.
- Every builder takes keyword arguments only, of JSON types: they are stored in each checkpoint
  (`TaskKwargs`), so that replay rebuilds the env and policy from the file alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from torch import nn

from common.human import Teaching

Expert = Callable[[dict[str, Any]], np.ndarray]
"""An expert maps the privileged state in an env's `info` to the action it would take."""


class TaskKwargs(NamedTuple):
    """The keyword arguments of a task's three builders, as stored in every checkpoint."""

    env: dict[str, Any]
    expert: dict[str, Any]
    policy: dict[str, Any]


@dataclass(frozen=True)
class Task:
    """Builders and measurements of one task (the contract is in this module's docstring).

    Attributes:
        name: task name written into shards and checkpoints.
        make_env: env kwargs -> env whose observations are uint8 images (C, H, W).
        make_expert: (env, expert kwargs) -> expert.
        make_policy: policy kwargs -> torch module mapping images to actions.
        final_error: info of an episode's last step -> the task's error (e.g. distance to goal).
        error_series: info of one step -> named distances plotted against time in replay.
        success_distance: the error at or below which an episode succeeds, drawn on plots.
        teaching: how a person watches and steers the task (`--expert human`), or None.
    """

    name: str
    make_env: Callable[..., gym.Env]
    make_expert: Callable[..., Expert]
    make_policy: Callable[..., nn.Module]
    final_error: Callable[[dict[str, Any]], float]
    error_series: Callable[[dict[str, Any]], dict[str, float]]
    success_distance: float
    teaching: Teaching | None = None
