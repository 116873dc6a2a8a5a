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
- `training` names the module of the task's training script, run as `python -m MODULE`, whose
  `Config` (a common.settings.DaggerConfig) holds the task's defaults; the benchmark varies them.
- Optionally, `teaching` (common.human.Teaching) says how a person steers the task with keys, for
  `--expert human`; `flags`, `position`, `draw_world` and `speed_reference` say what the benchmark
  tracks and draws; `breakdown` sorts failed episodes by kind for replay's --breakdown; and an
  expert with a `phase(info)` method returning an Enum gets D's samples counted per phase in the
  metrics.
- Every builder takes keyword arguments only, of JSON types: they are stored in each checkpoint
  (`TaskKwargs`), so that replay rebuilds the env and policy from the file alone.

A task is found by its package's name: `load_task(NAME)` imports NAME.task, and the tasks of this
repository are its folders that hold a task.py (`task_names`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import numpy as np
from torch import nn

from common.human import Teaching
from common.settings import DaggerConfig

if TYPE_CHECKING:
    from matplotlib.axes import Axes

ROOT = Path(__file__).resolve().parents[1]  # the repository: its folders with a task.py are its tasks

Expert = Callable[[dict[str, Any]], np.ndarray]
"""An expert maps the privileged state in an env's `info` to the action it would take."""


@dataclass
class Episode:
    """What one episode did.

    Attributes:
        ever: for each boolean info key asked for, whether it was true at any step (reset included).
        at_end: for the same keys, their value at the last step.
    """

    seed: int
    success: bool
    final_error: float
    length: int
    outcome: str
    series: list[dict[str, float]] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    ever: dict[str, bool] = field(default_factory=dict)
    at_end: dict[str, bool] = field(default_factory=dict)


class Breakdown(Protocol):
    """Sorts a driver's failed episodes by what went wrong (replay's and demo_expert's --breakdown).

    Attributes:
        env: the env to play the episodes in: the task's env, wrapped to watch what the driver
            cannot see, such as the info of an episode's last step.
    """

    env: gym.Env

    def record(self, episode: Episode) -> None:
        """Take in an episode just played in `env`."""

    def report(self) -> tuple[list[str], dict[str, Any]]:
        """The lines to print, and what --json gets under "breakdown"."""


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
        training: module of the training script (`python -m MODULE`), whose `Config` has the defaults.
        teaching: how a person watches and steers the task (`--expert human`), or None.
        flags: boolean info keys the benchmark counts per episode (ever true, true at the end).
        position: info key of the robot's (x, y), kept for the benchmark's visit heatmap; "" keeps none.
        draw_world: draws the world's fixed parts on a matplotlib Axes in the position's coordinates,
            under the heatmap, and returns the world's side; None draws no heatmap.
        speed_reference: image size -> a stock env of the same world whose image comes from render(),
            timed against make_env by the benchmark (bench/env_speed.py); None times nothing.
        breakdown: env -> a Breakdown of its episodes' failures; None: the task has no kinds of
            failure beyond its outcomes (success, collision, timeout).
        env_id: the gymnasium id make_env is registered under, which a Minari dataset of the task
            names so that `recover_environment()` builds its env; "" for none.
    """

    name: str
    make_env: Callable[..., gym.Env]
    make_expert: Callable[..., Expert]
    make_policy: Callable[..., nn.Module]
    final_error: Callable[[dict[str, Any]], float]
    error_series: Callable[[dict[str, Any]], dict[str, float]]
    success_distance: float
    training: str
    teaching: Teaching | None = None
    flags: tuple[str, ...] = ()
    position: str = ""
    draw_world: Callable[[Axes], float] | None = None
    speed_reference: Callable[[int], gym.Env] | None = None
    breakdown: Callable[[gym.Env], Breakdown] | None = None
    env_id: str = ""

    def config(self) -> type[DaggerConfig]:
        """The training script's Config: the task's default settings."""
        return importlib.import_module(self.training).Config


def load_task(name: str) -> Task:
    """The TASK of module NAME.task.

    Raises:
        ValueError: there is no such module, or it builds no Task named `name`.
    """
    try:
        module = importlib.import_module(f"{name}.task")
    except ModuleNotFoundError as e:
        if not f"{name}.task".startswith(str(e.name)):  # the task exists, one of its imports does not
            raise
        raise ValueError(f"no task {name!r}: no module {name}.task on the path") from None
    task = getattr(module, "TASK", None)
    if not isinstance(task, Task) or task.name != name:
        raise ValueError(f"{name}.task must build TASK, a common.task.Task named {name!r}")
    return task


def task_names() -> list[str]:
    """The tasks of this repository: its folders that hold a task.py."""
    return sorted(p.parent.name for p in ROOT.glob("*/task.py") if p.parent.name != "common")
