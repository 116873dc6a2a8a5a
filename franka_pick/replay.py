"""Replay a trained franka_pick policy, acting from camera images only.

    python -m franka_pick.replay models/franka_pick/pretrained.pth --episodes 15 --seed 0 --plot errors.png
    python -m franka_pick.replay models/franka_pick/pretrained.pth --goal random --episodes 200   # new goals
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.cli import arg
from common.replay import ReplayConfig, replay_main
from franka_pick.env import GOAL_MODES
from franka_pick.task import TASK


@dataclass
class Config(ReplayConfig):
    """Replay a franka_pick checkpoint."""

    goal: str = arg("", "goal to replay with instead of the checkpoint's: fixed or random", choices=("", *GOAL_MODES))

    def env_overrides(self) -> dict[str, Any]:
        return {"goal": self.goal} if self.goal else {}


if __name__ == "__main__":
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m franka_pick.replay", config=Config)
