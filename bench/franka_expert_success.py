"""Success rate of the FSM expert on FrankaPick, with its failures sorted by kind.

    python -m bench.franka_expert_success --episodes 200 --seed 0
    python -m bench.franka_expert_success --episodes 200 --seed 0 --noise 0.3

Episode k uses seed SEED + k. `--noise` adds Gaussian noise of that standard deviation to every
executed action (clipped to [-1, 1]), which drives the arm into states off the expert's own path,
as a student's actions do under DAgger; the expert is still asked at every step.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass

import numpy as np

from franka_pick.env import FrankaPickEnv
from franka_pick.expert import FSMExpert, Phase


@dataclass
class Outcome:
    """How one episode ended."""

    success: bool
    kind: str
    length: int


def run_episode(env: FrankaPickEnv, expert: FSMExpert, seed: int, noise: float, rng: np.random.Generator) -> Outcome:
    """Let the expert drive one episode from `env.reset(seed=seed)`.

    Args:
        env: the env.
        expert: the expert.
        seed: reset seed.
        noise: standard deviation of the Gaussian noise added to the executed action.
        rng: draws the noise.
    """
    _, info = env.reset(seed=seed)
    grasped = False
    length = 0
    while True:
        action = expert(info)
        if noise > 0:
            action = np.clip(action + rng.normal(0.0, noise, action.shape), -1.0, 1.0)
        _, _, terminated, truncated, info = env.step(action)
        length += 1
        grasped |= info["grasp"]
        if terminated or truncated:
            break
    if info["success"]:
        kind = "success"
    elif info["object"][2] < 0:
        kind = "cube off the table"
    elif not grasped:
        kind = "never grasped"
    elif expert.phase(info) is Phase.MOVE_TO_GOAL:
        kind = "held at timeout"
    else:
        kind = "dropped, not picked up again"
    return Outcome(bool(info["success"]), kind, length)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="number of episodes; episode k uses seed SEED + k")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--noise", type=float, default=0.0, help="std of Gaussian noise on executed actions")
    args = parser.parse_args()
    env = FrankaPickEnv()
    expert = FSMExpert(distance_threshold=env.distance_threshold)
    rng = np.random.default_rng(args.seed)
    outcomes = [run_episode(env, expert, args.seed + k, args.noise, rng) for k in range(args.episodes)]
    env.close()
    successes = sum(o.success for o in outcomes)
    lengths = [o.length for o in outcomes if o.success]
    print(
        f"FSM expert, seeds {args.seed}..{args.seed + args.episodes - 1}, action noise {args.noise}: "
        f"{successes}/{args.episodes} successes ({successes / args.episodes:.1%})"
    )
    if lengths:
        print(f"  steps to success: mean {np.mean(lengths):.1f}, max {max(lengths)} (episode limit {env.max_steps})")
    for kind, count in Counter(o.kind for o in outcomes if not o.success).most_common():
        print(f"  failed, {kind}: {count}")


if __name__ == "__main__":
    main()
