"""Let the potential-field expert drive path2d, with the same outputs as replay.

python -m path2d.demo_expert --episodes 200 --seed 0 --json expert.json
python path2d/demo_expert.py --episodes 15   # the same, run as a file
python -m path2d.demo_expert --episodes 200 --seed 0 --layout-mode random
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C while the imports load ends quietly; main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from dataclasses import dataclass
from typing import Any

from common.cli import arg
from common.replay import DemoConfig, demo_main
from path2d.expert import FORMULAS
from path2d.layout import LAYOUT_MODES
from path2d.task import TASK


@dataclass
class Config(DemoConfig):
    """Expert demonstrations."""

    formula: str = arg("robust", "expert field: robust, or the report's formula as written", choices=FORMULAS)
    layout_mode: str = arg(
        "fixed", "world: the report's fixed layout, or random squares and goal each episode", choices=LAYOUT_MODES
    )
    image_size: int = arg(64, "side of the observation image, pixels")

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
