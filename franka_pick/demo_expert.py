"""Let the FSM expert drive franka_pick, with the same outputs as replay.

    python -m franka_pick.demo_expert --episodes 200 --seed 0 --json expert.json
    python -m franka_pick.demo_expert --task sort --episodes 200 --seed 0
"""

from __future__ import annotations

from dataclasses import dataclass

from common.cli import arg, guarded, parse_config
from common.replay import EpisodesConfig, play
from franka_pick.env import GOAL_MODES, TASKS
from franka_pick.task import TASK

PROG = "python -m franka_pick.demo_expert"


@dataclass
class Config(EpisodesConfig):
    """Expert demonstrations."""

    image_size: int = arg(64, "side of the observation image, pixels")
    task: str = arg("pick", "pick: the cube to the goal; sort: a cube or a sphere, each to its own goal", choices=TASKS)
    goal: str = arg("fixed", "fixed: the goal at (0.2, 0); random: a new goal on the table each episode (pick only)",
                    choices=GOAL_MODES)


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)

    def make_actor(env):
        expert = TASK.make_expert(env)
        return lambda obs, info: expert(info)

    play(TASK, {"image_size": cfg.image_size, "task": cfg.task, "goal": cfg.goal}, make_actor, cfg, label="FSM expert")


if __name__ == "__main__":
    guarded(main, (ValueError, OSError, RuntimeError), PROG)
