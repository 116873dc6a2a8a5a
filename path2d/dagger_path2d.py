"""Train a CNN to drive the 2D robot from pixels with DAgger, taught by the potential-field expert.

    python -m path2d.dagger_path2d                  # the report's settings: b = 0.9, T = 100, lr = 1e-4
    python path2d/dagger_path2d.py                  # the same, run as a file
    python -m path2d.dagger_path2d --layout-mode random --policy field --models-dir models/path2d_random \
        --data-dir data/path2d_random               # new squares and goal every episode
    python -m path2d.dagger_path2d --help           # every flag and its default
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

from dataclasses import dataclass

from common.cli import arg, check_range, new_default
from common.dagger import dagger_main
from common.settings import DaggerConfig, TaskKwargs
from path2d.expert import FORMULAS
from path2d.layout import LAYOUT_MODES
from path2d.model import POLICIES
from path2d.task import TASK


@dataclass
class Config(DaggerConfig):
    """DAgger on path2d."""

    models_dir: str = new_default(DaggerConfig, "models_dir", "models/path2d")
    data_dir: str = new_default(DaggerConfig, "data_dir", "data/path2d")
    # Half the CPU time of 64, at the same held-out success over 3 seeds (bench.run --compare).
    batch_size: int = new_default(DaggerConfig, "batch_size", 32)
    formula: str = arg("robust", "expert field: robust, or the report's formula as written", choices=FORMULAS)
    kp1: float = arg(1.0, "expert goal gain")
    kp2: float = arg(2.0, "expert obstacle gain")
    obstacle_clip: float = arg(150.0, "expert clip of the summed obstacle term")
    d: float = arg(20.0, "expert obstacle influence distance, world pixels")
    layout_mode: str = arg(
        "fixed", "world: the report's fixed layout, or random squares and goal each episode", choices=LAYOUT_MODES
    )
    policy: str = arg(
        "image",
        "the CNN: image (common.model.ImagePolicy), image-bn (the same with batch normalisation, which helps it "
        "learn many different worlds) or field (FieldPolicy: an action per place, read at the robot; it carries "
        "over to unseen random layouts)",
        choices=POLICIES,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, 0, 100, "kp1", "kp2")
        check_range(self, 1e-6, 1e6, "d", "obstacle_clip")
        if self.policy == "field" and (self.policy_heads > 1 or self.risk_head):
            raise ValueError("--policy-heads, --risk-head: a field policy has one head; use --policy image or image-bn")

    def task_kwargs(self) -> TaskKwargs:
        """The env's image size and layout mode; the expert's field; the CNN's size and normalisation."""
        return TaskKwargs(
            env={"image_size": self.image_size, "layout_mode": self.layout_mode},
            expert={
                "formula": self.formula,
                "kp1": self.kp1,
                "kp2": self.kp2,
                "obstacle_clip": self.obstacle_clip,
                "d": self.d,
            },
            policy={
                "image_size": self.image_size,
                "batch_norm": self.policy == "image-bn",
                "field": self.policy == "field",
                **self.head_kwargs(),
            },
        )


def main() -> None:
    dagger_main(TASK, Config, __doc__.splitlines()[0], prog="python -m path2d.dagger_path2d")


if __name__ == "__main__":
    main()
