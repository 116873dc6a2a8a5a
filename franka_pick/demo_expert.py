"""Let the FSM expert drive franka_pick, with the same outputs as replay.

python -m franka_pick.demo_expert --episodes 200 --seed 0 --json expert.json
python franka_pick/demo_expert.py --episodes 15   # the same, run as a file
python -m franka_pick.demo_expert --variant sort --episodes 200 --seed 0
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from dataclasses import dataclass
from typing import Any

from common.cli import arg
from common.replay import DemoConfig, demo_main
from franka_pick.env import GOAL_MODES, VARIANTS
from franka_pick.task import TASK


@dataclass
class Config(DemoConfig):
    """Expert demonstrations."""

    image_size: int = arg(64, "side of the observation image, pixels")
    variant: str = arg(
        "pick", "pick: the cube to the goal; sort: a cube or a sphere, each to its own goal", choices=VARIANTS
    )
    goal_mode: str = arg(
        "fixed",
        "fixed: the goal at (0.2, 0); random: a new goal on the table each episode (pick only)",
        choices=GOAL_MODES,
    )

    def label(self) -> str:
        return "FSM expert"

    def env_kwargs(self) -> dict[str, Any]:
        return {"image_size": self.image_size, "variant": self.variant, "goal_mode": self.goal_mode}


def main() -> None:
    demo_main(TASK, Config, __doc__.splitlines()[0], prog="python -m franka_pick.demo_expert")


if __name__ == "__main__":
    main()
