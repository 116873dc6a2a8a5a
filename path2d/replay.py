"""Replay a trained path2d policy, acting from images only.

python -m path2d.replay models/path2d/pretrained.pth --episodes 15 --seed 0 --plot errors.png
python path2d/replay.py models/path2d/pretrained.pth   # the same, run as a file
python -m path2d.replay models/path2d/pretrained.pth --layout-mode random --episodes 200   # on new worlds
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
from path2d.layout import LAYOUT_MODES
from path2d.task import TASK


@dataclass
class Config(ReplayConfig):
    """Replay a path2d checkpoint."""

    layout_mode: str = arg(
        "", "world to replay on instead of the checkpoint's: fixed or random", choices=("", *LAYOUT_MODES)
    )

    def env_overrides(self) -> dict[str, Any]:
        return {"layout_mode": self.layout_mode} if self.layout_mode else {}


def main() -> None:
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m path2d.replay", config=Config)


if __name__ == "__main__":
    main()
