"""Steps per second, with the image rendered every step, of a task's env and of its stock counterpart.

    python -m bench.env_speed --task franka_pick --steps 300 --rounds 3

The stock env is the task's `speed_reference` (for franka_pick, panda-gym's PandaPickAndPlace-v3
with the Tiny renderer), whose image comes from render(), called after every step at the same
resolution as the task's observation; the task's own env returns the image from step. Both take
random actions and reset when an episode ends. Rounds alternate between the two, so that a
background load slows both alike; the median round is printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import statistics
import time
from dataclasses import dataclass

import gymnasium as gym

from common.cli import arg, guarded, parse_config
from common.task import Task, load_task

PROG = "python -m bench.env_speed"
STOCK, OURS = "stock", "ours"


@dataclass
class Config:
    """Steps per second of a task's env and of its stock counterpart, rendering every step."""

    task: str = arg("franka_pick", "the task (its package's name); it must name a speed_reference")
    steps: int = arg(300, "timed steps per env and round")
    rounds: int = arg(3, "alternating rounds; the median is printed")
    image_size: int = arg(64, "side of the square image, pixels")


def steps_per_second(env: gym.Env, steps: int, render: bool, seed: int = 0) -> float:
    """Time `steps` random steps of `env`, calling env.render() after each when `render`."""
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


def compare(task: Task, steps: int, rounds: int, image_size: int = 64) -> dict[str, list[float]]:
    """Steps/s of the task's stock counterpart and of its env, in alternating rounds.

    Returns:
        STOCK and OURS -> one rate per round.
    """
    if task.speed_reference is None:
        raise ValueError(f"task {task.name} names no speed_reference to time its env against")
    # name -> (env, whether step needs a render() call to produce the image)
    runs = {STOCK: (task.speed_reference(image_size), True), OURS: (task.make_env(image_size=image_size), False)}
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
    rates = compare(load_task(cfg.task), cfg.steps, cfg.rounds, n)
    print(f"{cfg.task}: {n}x{n} image every step, {cfg.steps} random steps x {cfg.rounds} rounds, steps/s:")
    medians = {name: statistics.median(values) for name, values in rates.items()}
    for name, values in rates.items():
        print(f"  {name:<6} median {medians[name]:7.1f}   rounds {', '.join(f'{v:.1f}' for v in values)}")
    print(f"  speed-up {medians[OURS] / medians[STOCK]:.1f}x")


if __name__ == "__main__":
    guarded(main, (ValueError,), PROG)
