"""Train a CNN to pick and place with the Franka from pixels with DAgger, taught by the FSM expert.

    python -m franka_pick.dagger_franka                   # b = 0.9, T = 200, lr = 1e-4, e = 0.05
    python -m franka_pick.dagger_franka --beta-base 0.3   # the report's b, which learns far less here
    python -m franka_pick.dagger_franka --task sort --models-dir models/franka_sort --data-dir data/franka_sort
    python -m franka_pick.dagger_franka --help    # every flag and its default
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.checkpoint import CheckpointError
from common.cli import arg, guarded, new_default, parse_config
from common.dagger import DaggerConfig, run_dagger
from common.dataset import DatasetError
from franka_pick.env import GOAL_MODES, TASKS
from franka_pick.task import TASK

PROG = "python -m franka_pick.dagger_franka"


@dataclass
class Config(DaggerConfig):
    """DAgger on franka_pick."""

    iterations: int = new_default(DaggerConfig, "iterations", 20)
    steps_per_iter: int = new_default(DaggerConfig, "steps_per_iter", 200)
    train_steps: int = new_default(DaggerConfig, "train_steps", 600)
    augment_shift: int = new_default(DaggerConfig, "augment_shift", 2)
    val_episodes: int = new_default(DaggerConfig, "val_episodes", 100)
    models_dir: str = new_default(DaggerConfig, "models_dir", "models/franka_pick")
    data_dir: str = new_default(DaggerConfig, "data_dir", "data/franka_pick")
    task: str = arg("pick", "pick: the cube to the goal; sort: a cube or a sphere, each to its own goal", choices=TASKS)
    goal: str = arg("fixed", "fixed: the goal at (0.2, 0); random: a new goal on the table each episode (pick only)",
                    choices=GOAL_MODES)
    obj_range: float = arg(0.15, "the cube starts at 0 <= x <= range, -range <= y <= range (metres)")
    distance_threshold: float = arg(0.05, "e: success when the cube is this close to the goal (metres)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.image_size < 16:
            raise ValueError(f"--image-size must be >= 16 for the CNN, got {self.image_size}")
        if self.task not in TASKS:
            raise ValueError(f"--task must be one of {', '.join(TASKS)}, got {self.task!r}")
        if self.goal == "random" and self.task != "pick":
            raise ValueError("--goal random is for --task pick only")
        if not 0 <= self.obj_range <= 0.2:
            raise ValueError(f"--obj-range must be in [0, 0.2] metres, got {self.obj_range}")
        if self.distance_threshold <= 0:
            raise ValueError(f"--distance-threshold must be positive, got {self.distance_threshold}")

    def task_kwargs(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
        """The env's image size, start range, success radius, task and goal; the CNN's image size."""
        env = {"image_size": self.image_size, "obj_range": self.obj_range,
               "distance_threshold": self.distance_threshold, "task": self.task, "goal": self.goal}
        return env, {}, {"image_size": self.image_size}


def main() -> None:
    run_dagger(TASK, parse_config(Config, __doc__.splitlines()[0], prog=PROG))


if __name__ == "__main__":
    guarded(main, (FileExistsError, DatasetError, CheckpointError, ValueError), PROG)
