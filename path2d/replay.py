"""Replay a trained path2d policy, acting from images only.

    python -m path2d.replay models/path2d/pretrained.pth --episodes 15 --seed 0 --plot errors.png
    python -m path2d.replay models/path2d/pretrained.pth --layout random --episodes 200   # on new worlds
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.cli import arg
from common.replay import ReplayConfig, replay_main
from path2d.env import LAYOUTS
from path2d.task import TASK


@dataclass
class Config(ReplayConfig):
    """Replay a path2d checkpoint."""

    layout: str = arg("", "world to replay on instead of the checkpoint's: fixed or random", choices=("", *LAYOUTS))

    def env_overrides(self) -> dict[str, Any]:
        return {"layout": self.layout} if self.layout else {}


if __name__ == "__main__":
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m path2d.replay", config=Config)
