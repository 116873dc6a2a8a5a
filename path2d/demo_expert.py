"""Let the potential-field expert drive path2d, with the same outputs as replay.

python -m path2d.demo_expert --episodes 200 --seed 0 --json expert.json
python path2d/demo_expert.py --episodes 15   # the same, run as a file
python -m path2d.demo_expert --episodes 200 --seed 0 --layout-mode random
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
from path2d.dagger_path2d import Config as TrainConfig
from path2d.task import TASK


@dataclass
class Config(DemoConfig):
    """Expert demonstrations."""

    formula: str = new_default(TrainConfig, "formula", "robust")
    layout_mode: str = new_default(TrainConfig, "layout_mode", "fixed")
    image_size: int = new_default(TrainConfig, "image_size", 64)

    def label(self) -> str:
        return f"APF expert ({self.formula})"

    def env_kwargs(self) -> dict[str, Any]:
        return {"image_size": self.image_size, "layout_mode": self.layout_mode}

    def expert_kwargs(self) -> dict[str, Any]:
        return {"formula": self.formula}


def main() -> None:
    demo_main(TASK, Config, __doc__.splitlines()[0], prog="python -m path2d.demo_expert")


if __name__ == "__main__":
    main()
