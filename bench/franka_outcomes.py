"""How a FrankaPick driver's episodes end: successes, failures sorted by kind, and per shape on the sort task.

    python -m bench.franka_outcomes --episodes 200 --seed 0                        # the FSM expert
    python -m bench.franka_outcomes --success placed --noise 0.3                   # placing, its actions noisy
    python -m bench.franka_outcomes --model models/franka_pick/pretrained_place.pth --episodes 200 --seed 0
    python -m bench.franka_outcomes --model models/franka_pick/pretrained.pth --success placed  # trained under near
    python -m bench.franka_outcomes --model models/franka_pick/pretrained_sort.pth --episodes 200 --seed 0

Episode k uses seed SEED + k, in the env the checkpoint stores (the default env for the expert),
judged by its success criterion or by --success's: "near" (the report's: the cube's centre within
e of the goal's) or "placed" (the cube lying at rest on the goal square, let go, for a few steps;
FrankaPickEnv._placed). `--noise` adds Gaussian noise of that standard deviation to every executed
action (clipped to [-1, 1]), which drives the arm off the driver's own path, as a student's
actions do under DAgger; the driver is still asked at every step. A failed episode is put under
the first kind that fits:

    object off the table    it fell off the table;
    at the other goal       sort only: it ended within e of the other shape's goal, held or not;
    never grasped           both fingers never touched the cube at once;
    held at the end         still in the fingers when time ran out: over the goal (carried
                            there and never let go, which the near criterion counts a success)
                            or away from it;
    early release           the fingers opened on the grasped cube away from the goal (the last
                            time it left the fingers), and it was not picked up again;
    dropped in transit      the cube slipped out of closing fingers away from the goal;
    let go over the goal    the cube left the fingers over the square, and then either ended
                            off it (bounced, slid, or was pushed) or lay on it without being
                            placed (touched by the fingers, or fingers closed) when time ran out.

On the sort task each shape's episodes are also counted as the README's breakdown reads them:
right goal (a success), wrong goal (at the other goal), drop (off the table, early release,
dropped in transit) and timeout (every other failure: the object never grasped, still held, or
let go over its goal but not placed).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch

from bench.probes import describe
from common.checkpoint import CheckpointError, load_policy
from common.cli import arg, check_minimum, guarded, parse_config
from common.fileio import atomic_write_bytes
from common.rollout import Actor, Episode, expert_actor, policy_actor, run_episode
from franka_pick.env import OBJECT_SIZE, PLACED_HEIGHT_TOLERANCE, SUCCESS_MODES
from franka_pick.task import TASK

PROG = "python -m bench.franka_outcomes"
DROPS = ("object off the table", "early release", "dropped in transit")
WRONG_GOAL = "at the other goal"


@dataclass
class Config:
    """How seeded FrankaPick episodes end."""

    episodes: int = arg(200, "number of episodes; episode k uses seed SEED + k")
    seed: int = arg(0, "seed of the first episode")
    model: str = arg("", "checkpoint to evaluate in its own env; empty: the FSM expert")
    success: str = arg(
        "",
        "success criterion: near or placed; empty: the checkpoint's own (near for the expert)",
        choices=("", *SUCCESS_MODES),
    )
    noise: float = arg(0.0, "std of Gaussian noise on every executed action (seeded by --seed)")
    json: str = arg("", "write the counts, failures by kind and their seeds to this JSON file")

    def __post_init__(self) -> None:
        check_minimum(self, 1, "episodes")
        check_minimum(self, 0, "seed", "noise")


@dataclass
class LetGo:
    """The last time the cube left the fingers (both touched it, then not).

    Attributes:
        opened: the gripper command of that step opened the fingers (> 0): a release, not a slip.
        over_goal: the cube's centre was within the success radius of the goal's, seen from above.
    """

    opened: bool
    over_goal: bool


class Watch(gym.Wrapper):
    """Keeps the info of the latest step and the last time the cube left the fingers.

    The actor never sees the info of an episode's last step, which tells how it ended.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.info: dict[str, Any] = {}
        self.let_go: LetGo | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, self.info = super().reset(**kwargs)
        self.let_go = None
        return obs, self.info

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        before = self.info
        obs, reward, terminated, truncated, self.info = super().step(action)
        if before["grasp"] and not self.info["grasp"]:
            self.let_go = LetGo(float(np.asarray(action)[3]) > 0, over_goal(before, self.unwrapped.distance_threshold))
        return obs, reward, terminated, truncated, self.info


def over_goal(info: dict[str, Any], radius: float) -> bool:
    """Whether the cube's centre is within `radius` of the goal's, seen from above."""
    return bool(np.linalg.norm(np.asarray(info["object"])[:2] - np.asarray(info["goal"])[:2]) < radius)


def failure(
    episode: Episode,
    last_info: dict[str, Any],
    let_go: LetGo | None,
    radius: float,
    other_goals: Sequence[np.ndarray] = (),
) -> str:
    """What went wrong in a failed episode (the kinds of this module's docstring).

    Args:
        episode: the episode, with the "grasp" flag tracked.
        last_info: the info of its last step.
        let_go: the last time the cube left the fingers, if it did.
        radius: the env's success radius.
        other_goals: the goals of the sort task's other shapes.
    """
    if last_info["object"][2] < 0:
        return "object off the table"
    if any(over_goal({**last_info, "goal": goal}, radius) for goal in other_goals):
        return WRONG_GOAL
    if not episode.ever["grasp"]:
        return "never grasped"
    if episode.at_end["grasp"] or let_go is None:
        return f"held at the end, {'over the goal' if over_goal(last_info, radius) else 'away from the goal'}"
    if not let_go.over_goal:
        return "early release" if let_go.opened else "dropped in transit"
    on_goal = over_goal(last_info, radius) and abs(last_info["object"][2] - OBJECT_SIZE / 2) < PLACED_HEIGHT_TOLERANCE
    return f"let go over the goal, {'on it but not placed at the end' if on_goal else 'ended off it'}"


def with_noise(act: Actor, std: float, rng: np.random.Generator) -> Actor:
    """`act` with Gaussian noise of standard deviation `std` added to each action, clipped to [-1, 1]."""

    def noisy(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        action = np.asarray(act(obs, info))
        return np.clip(action + rng.normal(0.0, std, action.shape), -1.0, 1.0).astype(np.float32)

    return noisy


def outcome(kind: str | None) -> str:
    """The sort breakdown's column of an episode that failed with `kind` (None: it succeeded)."""
    if kind is None:
        return "right goal"
    if kind == WRONG_GOAL:
        return "wrong goal"
    return "drop" if kind in DROPS else "timeout"


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    if cfg.model:
        policy, ckpt = load_policy(cfg.model, TASK)
        env = TASK.make_env(**{**ckpt["env"], **({"success": cfg.success} if cfg.success else {})})
        act: Actor = policy_actor(policy, torch.device("cpu"))
        label = cfg.model
    else:
        env = TASK.make_env(**({"success": cfg.success} if cfg.success else {}))
        act, label = expert_actor(TASK.make_expert(env)), "FSM expert"
    if cfg.noise > 0:
        act = with_noise(act, cfg.noise, np.random.default_rng(cfg.seed))
    goals = {shape: np.asarray(goal) for shape, goal in env.scene.goals.items()}
    watched = Watch(env)
    episodes: list[Episode] = []
    failed: dict[str, list[int]] = {}
    by_shape: dict[str, Counter[str]] = {shape: Counter() for shape in goals}
    for seed in range(cfg.seed, cfg.seed + cfg.episodes):
        episode = run_episode(watched, TASK, act, seed, flags=("grasp",))
        episodes.append(episode)
        kind = None
        if not episode.success:
            shape = watched.info["shape"]
            others = [goal for other, goal in goals.items() if other != shape]
            kind = failure(episode, watched.info, watched.let_go, env.distance_threshold, others)
            failed.setdefault(kind, []).append(seed)
        by_shape[watched.info["shape"]][outcome(kind)] += 1
    env.close()
    stats = describe(episodes)
    low, high = stats["wilson95"]
    lengths = [e.length for e in episodes if e.success]
    noise = f", action noise {cfg.noise:g}" if cfg.noise else ""
    print(
        f"{label}, {env.success} criterion{noise}, seeds {cfg.seed}..{cfg.seed + cfg.episodes - 1}: "
        f"{stats['successes']}/{cfg.episodes} successes ({stats['success_rate']:.1%}, Wilson 95% {low:.1%}-{high:.1%})"
    )
    if lengths:
        print(
            f"  steps to success: mean {np.mean(lengths):.1f}, median {np.median(lengths):.0f}, "
            f"max {max(lengths)} (episode limit {env.max_steps})"
        )
    print(f"  grasped in {stats['grasps']} episodes; bench.probes.early_release (let go, not placed): ", end="")
    print(stats["early_releases"])
    counts = Counter({kind: len(seeds) for kind, seeds in failed.items()})
    for kind, count in counts.most_common():
        shown = ", ".join(map(str, failed[kind][:10])) + (", ..." if count > 10 else "")
        print(f"  failed, {kind}: {count} (seeds {shown})")
    columns = ("right goal", "wrong goal", "drop", "timeout")
    if len(goals) > 1:
        print(f"  {'shape':<8}" + "".join(f"{c:>12}" for c in columns) + f"{'episodes':>10}")
        for shape, tally in by_shape.items():
            print(f"  {shape:<8}" + "".join(f"{tally[c]:>12}" for c in columns) + f"{sum(tally.values()):>10}")
    if cfg.json:
        result = {
            **stats,
            "model": label,
            "success_criterion": env.success,
            "seed": cfg.seed,
            "episode_lengths": [e.length for e in episodes],
            "failures": {kind: failed[kind] for kind, _ in counts.most_common()},
            **(
                {"by_shape": {shape: {c: t[c] for c in columns} for shape, t in by_shape.items()}}
                if len(goals) > 1
                else {}
            ),
        }
        atomic_write_bytes(cfg.json, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    guarded(main, (CheckpointError, ValueError, OSError), PROG)
