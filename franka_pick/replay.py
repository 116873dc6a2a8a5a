"""Replay a trained franka_pick policy, acting from camera images only.

python -m franka_pick.replay models/franka_pick/pretrained.pth --episodes 15 --seed 0 --plot errors.png
python franka_pick/replay.py models/franka_pick/pretrained.pth   # the same, run as a file
python -m franka_pick.replay models/franka_pick/pretrained.pth --video run.gif --video-camera both
python -m franka_pick.replay models/franka_pick/pretrained.pth --goal-mode random --episodes 200   # new goals
python -m franka_pick.replay models/franka_pick/pretrained_place.pth --episodes 200 --seed 0   # placed, as trained
python -m franka_pick.replay models/franka_pick/pretrained.pth --success placed --episodes 200   # must let go too
python -m franka_pick.replay models/franka_pick/pretrained.pth --push 0.1 --episodes 200   # pushed once, 10 cm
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

from common.cli import arg
from common.replay import ReplayConfig, replay_main
from franka_pick.env import RENDER_VIEWS, SUCCESS_MODES
from franka_pick.scene import GOAL_MODES
from franka_pick.task import TASK


@dataclass
class Config(ReplayConfig):
    """Replay a franka_pick checkpoint."""

    goal_mode: str = arg(
        "", "goal to replay with instead of the checkpoint's: fixed or random", choices=("", *GOAL_MODES)
    )
    success: str = arg(
        "", "success criterion to replay with instead of the checkpoint's: near or placed", choices=("", *SUCCESS_MODES)
    )
    push: float = arg(0.0, "push the end effector this far (metres) once per episode, at a seeded step and direction")
    video_camera: str = arg(
        "policy",
        "what --video records: the policy's own camera, an overview of the arm, object and goal, or both side by side",
        choices=RENDER_VIEWS,
    )

    def env_overrides(self) -> dict[str, Any]:
        overrides = {"goal_mode": self.goal_mode, "success": self.success}
        return {"render_view": self.video_camera, "push": self.push, **{k: v for k, v in overrides.items() if v}}


def main() -> None:
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m franka_pick.replay", config=Config)


if __name__ == "__main__":
    main()
