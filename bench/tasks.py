"""The tasks the benchmark measures, by name: each one's Task, training Config and what its episodes track."""

from __future__ import annotations

from dataclasses import dataclass

from common.dagger import DaggerConfig
from common.task import Task
from franka_pick.dagger_franka import Config as FrankaConfig
from franka_pick.task import TASK as FRANKA
from path2d.dagger_path2d import Config as Path2DConfig
from path2d.layout import Layout
from path2d.task import TASK as PATH2D


@dataclass(frozen=True)
class TaskSpec:
    """How the benchmark trains and measures one task.

    Attributes:
        task: the task.
        config: its training script's Config, whose defaults are the committed run.
        flags: boolean info keys tracked per episode (Episode.ever, Episode.at_end).
        position: info key of the robot's (x, y) for the visit heatmap; "" draws none.
        world: the layout the heatmap is drawn on.
        compare_speed: also time stock panda-gym against our env (bench/franka_render_speed.py).
    """

    task: Task
    config: type[DaggerConfig]
    flags: tuple[str, ...] = ()
    position: str = ""
    world: Layout | None = None
    compare_speed: bool = False


TASKS = {
    "path2d": TaskSpec(PATH2D, Path2DConfig, position="robot", world=Layout()),
    "franka_pick": TaskSpec(FRANKA, FrankaConfig, flags=("grasp",), compare_speed=True),
}
