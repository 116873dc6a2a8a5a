"""Let the potential-field expert drive path2d, with the same outputs as replay.

    python -m path2d.demo_expert --episodes 200 --seed 0 --json expert.json
    python -m path2d.demo_expert --episodes 200 --seed 0 --layout random
"""

from __future__ import annotations

from dataclasses import dataclass

from common.cli import arg, guarded, parse_config
from common.replay import EpisodesConfig, play
from path2d.env import LAYOUTS
from path2d.expert import FORMULAS
from path2d.task import TASK

PROG = "python -m path2d.demo_expert"


@dataclass
class Config(EpisodesConfig):
    """Expert demonstrations."""

    formula: str = arg("robust", "expert field: robust, or the report's formula as written", choices=FORMULAS)
    layout: str = arg("fixed", "world: the report's fixed layout, or random squares and goal each episode",
                      choices=LAYOUTS)
    image_size: int = arg(64, "side of the observation image, pixels")


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    expert_kwargs = {"formula": cfg.formula}

    def make_actor(env):
        expert = TASK.make_expert(env, **expert_kwargs)
        return lambda obs, info: expert(info)

    env_kwargs = {"image_size": cfg.image_size, "layout": cfg.layout}
    play(TASK, env_kwargs, make_actor, cfg, label=f"APF expert ({cfg.formula})")


if __name__ == "__main__":
    guarded(main, (ValueError, OSError), PROG)
