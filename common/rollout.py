"""Running episodes with any actor, and measuring them."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from common.model import novelty
from common.settings import check_device
from common.task import Episode, Expert, Task

Actor = Callable[[np.ndarray, dict[str, Any]], np.ndarray]
"""Chooses an action from the observation and the info (a policy must read only the observation)."""


def resolve_device(name: str) -> torch.device:
    """'auto' is CUDA when available, else the CPU; a CUDA device must exist on this machine.

    Raises:
        ValueError: naming --device, for a name check_device refuses or a CUDA device this machine lacks.
    """
    check_device(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"--device {name}: CUDA is not available on this machine")
        index, count = int(name.partition(":")[2] or 0), torch.cuda.device_count()
        if index >= count:
            raise ValueError(f"--device {name}: this machine has {count} CUDA device(s), numbered from 0")
    return torch.device(name)


def policy_actor(
    policy: nn.Module, device: torch.device, observe: Callable[[float, float | None], None] | None = None
) -> Actor:
    """Wrap a policy so it acts from the image alone.

    Args:
        observe: told, at each state it acts in, the novelty (common.model.novelty, in units of the
            policy's action scale) of a policy of several heads, which acts with their mean as on its
            own, and its risk head's probability that the episode fails from there (None without one).
    """
    scale = float(getattr(policy, "action_scale", 1.0))

    def act(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(obs)).unsqueeze(0).to(device)
            if observe is None:
                return policy(x)[0].cpu().numpy()
            heads, failure = policy.forward_all(x)
            observe(float(novelty(heads, scale)[0]), None if failure is None else float(torch.sigmoid(failure[0])))
            return heads.mean(dim=0)[0].cpu().numpy()

    policy.eval()
    return act


def expert_actor(expert: Expert) -> Actor:
    """Let the expert act: it reads the privileged state in info, never the image."""
    return lambda obs, info: expert(info)


class EpisodeTrace:
    """What one episode did so far, step by step; Episode is the finished record.

    Args:
        task: gives the error measures.
        seed: the episode's reset seed.
        info: the info of the reset.
        frame: the reset's rendered frame, or None.
        record: keep the error series and the frames.
        flags: boolean info keys (such as "grasp") to track in Episode.ever and Episode.at_end.
    """

    def __init__(
        self, task: Task, seed: int, info: dict[str, Any], frame: np.ndarray | None, record: bool, flags: Sequence[str]
    ) -> None:
        self.task, self.seed, self.record, self.flags = task, seed, record, tuple(flags)
        self.series = [task.error_series(info)] if record else []
        self.frames = [frame] if record and frame is not None else []
        self.ever = {key: bool(info[key]) for key in self.flags}
        self.length = 0

    def step(self, info: dict[str, Any], frame: np.ndarray | None, terminated: bool, truncated: bool) -> Episode | None:
        """Add a step; the finished Episode when it ended the episode, else None."""
        self.length += 1
        for key in self.flags:
            self.ever[key] |= bool(info[key])
        if self.record:
            self.series.append(self.task.error_series(info))
            if frame is not None:
                self.frames.append(frame)
        if not (terminated or truncated):
            return None
        outcome = "success" if info["success"] else "collision" if info.get("collision") else "timeout"
        error, at_end = float(self.task.final_error(info)), {key: bool(info[key]) for key in self.flags}
        return Episode(
            self.seed, bool(info["success"]), error, self.length, outcome, self.series, self.frames, self.ever, at_end
        )


def run_episode(
    env: gym.Env, task: Task, act: Actor, seed: int, record: bool = False, flags: Sequence[str] = ()
) -> Episode:
    """Run one episode from `env.reset(seed=seed)` until it terminates or is truncated.

    Args:
        env: the task's env.
        task: gives the error measures.
        act: the actor.
        seed: reset seed.
        record: keep the error series and, for an env with render_mode="rgb_array", the frames.
        flags: boolean info keys (such as "grasp") to track in Episode.ever and Episode.at_end.
    """

    def frame() -> np.ndarray | None:
        return env.render() if record and env.render_mode == "rgb_array" else None

    obs, info = env.reset(seed=seed)
    trace = EpisodeTrace(task, seed, info, frame(), record, flags)
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs, info))
        episode = trace.step(info, frame(), terminated, truncated)
        if episode is not None:
            return episode


def evaluate(
    env: gym.Env, task: Task, act: Actor, seeds: Sequence[int], record: bool = False, flags: Sequence[str] = ()
) -> list[Episode]:
    """Run one episode per seed (see run_episode)."""
    return [run_episode(env, task, act, int(s), record, flags) for s in seeds]


def summarize(episodes: Sequence[Episode]) -> dict[str, float]:
    """Success rate and mean final error of a set of episodes."""
    return {
        "success_rate": float(np.mean([e.success for e in episodes])),
        "mean_final_error": float(np.mean([e.final_error for e in episodes])),
    }
