"""Let the FSM expert drive franka_pick, with the same outputs as replay.

python -m franka_pick.demo_expert --episodes 200 --seed 0 --json expert.json
python franka_pick/demo_expert.py --episodes 15   # the same, run as a file
python -m franka_pick.demo_expert --variant sort --episodes 200 --seed 0
python -m franka_pick.demo_expert --success placed --episodes 200 --seed 0   # put down and let go
python -m franka_pick.demo_expert --variant stack --cubes 3 --episodes 200 --breakdown   # a tower of 3
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

from dataclasses import dataclass
from typing import Any

from common.cli import new_default
from common.replay import DemoConfig, demo_main
from franka_pick.dagger_franka import Config as TrainConfig
from franka_pick.replay import Config as ReplayConfig
from franka_pick.task import STACK_ONLY, TASK, stack_expert_settings, stack_settings


@dataclass
class Config(DemoConfig):
    """Expert demonstrations."""

    image_size: int = new_default(TrainConfig, "image_size", 64)
    variant: str = new_default(TrainConfig, "variant", "pick")
    goal_mode: str = new_default(TrainConfig, "goal_mode", "fixed")
    success: str = new_default(TrainConfig, "success", "near")
    cubes: int = new_default(TrainConfig, "cubes", 3)
    order: str = new_default(TrainConfig, "order", "shade")
    second_camera: str = new_default(TrainConfig, "second_camera", "beyond")
    stack_align: float = new_default(TrainConfig, "stack_align", 0.005)
    stack_release: float = new_default(TrainConfig, "stack_release", 0.008)
    push: float = new_default(ReplayConfig, "push", 0.0)

    def ineffective_settings(self) -> dict[str, str]:
        """--cubes and --order are for the stack variant alone."""
        return {} if self.variant == "stack" else dict(STACK_ONLY)

    def label(self) -> str:
        return "FSM expert"

    def env_kwargs(self) -> dict[str, Any]:
        return {
            "image_size": self.image_size,
            "variant": self.variant,
            "goal_mode": self.goal_mode,
            "success": self.success,
            "push": self.push,
            **stack_settings(self),
        }

    def expert_kwargs(self) -> dict[str, Any]:
        return stack_expert_settings(self)


def main() -> None:
    demo_main(TASK, Config, __doc__.splitlines()[0], prog="python -m franka_pick.demo_expert")


if __name__ == "__main__":
    main()
