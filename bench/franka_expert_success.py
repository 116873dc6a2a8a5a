"""Success rate of the FSM expert on FrankaPick, with its failures sorted by kind.

    python -m bench.franka_expert_success --episodes 200 --seed 0
    python -m bench.franka_expert_success --episodes 200 --seed 0 --noise 0.3

Episode k uses seed SEED + k. `--noise` adds Gaussian noise of that standard deviation to every
executed action (clipped to [-1, 1]), which drives the arm into states off the expert's own path,
as a student's actions do under DAgger; the expert is still asked at every step.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C while the imports load ends quietly; main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from collections import Counter
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from common.cli import arg, parse_config
from common.rollout import Actor, Episode, expert_actor, run_episode
from franka_pick.expert import FSMExpert, Phase
from franka_pick.task import TASK

PROG = "python -m bench.franka_expert_success"


@dataclass
class Config:
    """The FSM expert on seeded FrankaPick episodes."""

    episodes: int = arg(200, "number of episodes; episode k uses seed SEED + k")
    seed: int = arg(0, "seed of the first episode")
    noise: float = arg(0.0, "std of Gaussian noise on executed actions")


class LastInfo(gym.Wrapper):
    """Keeps the info of the latest step: the actor never sees the last one, which tells how the episode ended."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.info: dict[str, Any] = {}

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, self.info = super().step(action)
        return obs, reward, terminated, truncated, self.info


def with_noise(act: Actor, std: float, rng: np.random.Generator) -> Actor:
    """`act` with Gaussian noise of standard deviation `std` added to each action, clipped to [-1, 1]."""

    def noisy(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        action = act(obs, info)
        return np.clip(action + rng.normal(0.0, std, action.shape), -1.0, 1.0)

    return noisy


def failure(episode: Episode, last_info: dict[str, Any], expert: FSMExpert) -> str:
    """What went wrong in a failed episode.

    Args:
        episode: the episode, with the "grasp" flag tracked.
        last_info: the info of its last step.
        expert: the expert that drove it.
    """
    if last_info["object"][2] < 0:
        return "cube off the table"
    if not episode.ever["grasp"]:
        return "never grasped"
    if expert.phase(last_info) is Phase.MOVE_TO_GOAL:
        return "held at timeout"
    return "dropped, not picked up again"


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    env = TASK.make_env()
    expert = TASK.make_expert(env)
    act = expert_actor(expert)
    if cfg.noise > 0:
        act = with_noise(act, cfg.noise, np.random.default_rng(cfg.seed))
    watched = LastInfo(env)
    episodes: list[Episode] = []
    failures: Counter[str] = Counter()
    for seed in range(cfg.seed, cfg.seed + cfg.episodes):
        episode = run_episode(watched, TASK, act, seed, flags=("grasp",))
        episodes.append(episode)
        if not episode.success:
            failures[failure(episode, watched.info, expert)] += 1
    env.close()
    successes = sum(e.success for e in episodes)
    lengths = [e.length for e in episodes if e.success]
    print(
        f"FSM expert, seeds {cfg.seed}..{cfg.seed + cfg.episodes - 1}, action noise {cfg.noise}: "
        f"{successes}/{cfg.episodes} successes ({successes / cfg.episodes:.1%})"
    )
    if lengths:
        print(f"  steps to success: mean {np.mean(lengths):.1f}, max {max(lengths)} (episode limit {env.max_steps})")
    for kind, count in failures.most_common():
        print(f"  failed, {kind}: {count}")


if __name__ == "__main__":
    main()
