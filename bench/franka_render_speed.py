"""Steps per second, with the image rendered every step, of stock panda-gym and of FrankaPick.

    python -m bench.franka_render_speed --steps 300 --rounds 3

Stock is PandaPickAndPlace-v3 with the Tiny renderer and env.render() called after every step at
the same resolution as our observation; ours is FrankaPickEnv, whose step returns the image.
Both take random actions and reset when an episode ends. Rounds alternate between the two, so
that a background load slows both alike; the median round is printed.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import statistics
import time
from dataclasses import dataclass

import gymnasium as gym
import panda_gym  # noqa: F401  (registers PandaPickAndPlace-v3)

from common.cli import arg, parse_config
from franka_pick.env import FrankaPickEnv

PROG = "python -m bench.franka_render_speed"
STOCK = "stock panda-gym PandaPickAndPlace-v3"
OURS = "ours FrankaPick-v0"


@dataclass
class Config:
    """Steps per second of stock panda-gym and of FrankaPick, rendering every step."""

    steps: int = arg(300, "timed steps per env and round")
    rounds: int = arg(3, "alternating rounds; the median is printed")
    image_size: int = arg(64, "side of the square image, pixels")


def steps_per_second(env: gym.Env, steps: int, render: bool, seed: int = 0) -> float:
    """Time `steps` random steps of `env`.

    Args:
        env: the env to drive.
        steps: number of timed steps.
        render: call env.render() after each step, as the stock env needs to make an image.
        seed: seeds the first reset and the actions.

    Returns:
        Steps per second.
    """
    env.action_space.seed(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if render:
            env.render()
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def compare(steps: int, rounds: int, image_size: int = 64) -> dict[str, list[float]]:
    """Steps/s of the stock env and of ours in alternating rounds.

    Args:
        steps: timed steps per env and round.
        rounds: number of rounds.
        image_size: side of the square image, pixels.

    Returns:
        STOCK and OURS -> one rate per round.
    """
    n = image_size
    stock = gym.make("PandaPickAndPlace-v3", render_mode="rgb_array", renderer="Tiny", render_width=n, render_height=n)
    ours = FrankaPickEnv(image_size=n)
    # name -> (env, whether step needs a render() call to produce the image)
    runs = {STOCK: (stock, True), OURS: (ours, False)}
    for env, render in runs.values():  # warm up: the first renders load meshes
        steps_per_second(env, 10, render)
    rates: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(rounds):
        for name, (env, render) in runs.items():
            rates[name].append(steps_per_second(env, steps, render))
    for env, _ in runs.values():
        env.close()
    return rates


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    n = cfg.image_size
    rates = compare(cfg.steps, cfg.rounds, n)
    print(f"{n}x{n} image every step, {cfg.steps} random steps x {cfg.rounds} rounds, steps/s:")
    medians = {name: statistics.median(values) for name, values in rates.items()}
    for name, values in rates.items():
        print(f"  {name:<38} median {medians[name]:7.1f}   rounds {', '.join(f'{v:.1f}' for v in values)}")
    print(f"  speed-up {medians[OURS] / medians[STOCK]:.1f}x")


if __name__ == "__main__":
    main()
