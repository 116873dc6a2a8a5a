"""What the benchmark measures of episodes: the actions against the expert's, and how the episodes ended."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.stats import wilson_interval
from common.rollout import Actor, summarize
from common.task import Episode, Expert


@dataclass
class Probe:
    """An actor that also asks the expert about every state it acts in.

    It sums the squared error of its actions against the expert's labels and can keep the
    observations with their labels (a fixed set of states to score other policies on) and the
    robot's positions.

    Attributes:
        act: the actor that drives.
        expert: labels every state.
        keep_states: keep each observation and its label.
        position: info key of the robot's position to keep; "" keeps none.
    """

    act: Actor
    expert: Expert
    keep_states: bool = False
    position: str = ""
    squared_error: float = 0.0
    values: int = 0
    images: list[np.ndarray] = field(default_factory=list)
    labels: list[np.ndarray] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        action = np.asarray(self.act(obs, info))
        label = self.expert(info)
        self.squared_error += float(np.sum((action - label) ** 2))
        self.values += action.size
        if self.keep_states:
            self.images.append(obs)
            self.labels.append(label)
        if self.position:
            self.positions.append(np.asarray(info[self.position])[:2])
        return action

    @property
    def mse(self) -> float:
        """Mean squared error to the expert per action component, as common.train.mse measures it."""
        return self.squared_error / self.values


def early_release(episode: Episode) -> bool:
    """Whether the episode let the cube go before the goal.

    That is: the cube was grasped (both fingers touching it) at some step, the episode did not
    succeed, and at its last step the cube was not held. A cube held until the time ran out is
    not an early release, nor is a cube released on the goal (a success).
    """
    return episode.ever["grasp"] and not episode.success and not episode.at_end["grasp"]


def describe(episodes: list[Episode]) -> dict[str, Any]:
    """How a set of episodes went.

    Args:
        episodes: one policy's episodes; grasps are counted when they tracked the "grasp" flag.

    Returns:
        Successes with their Wilson 95% interval, mean final error, outcomes, mean time to goal
        (None without a success); grasps and early releases if tracked.
    """
    n, k = len(episodes), sum(e.success for e in episodes)
    lengths = [e.length for e in episodes if e.success]
    result = {
        "episodes": n,
        "successes": k,
        "success_rate": k / n,
        "wilson95": list(wilson_interval(k, n)),
        "mean_final_error": summarize(episodes)["mean_final_error"],
        "collisions": sum(e.outcome == "collision" for e in episodes),
        "timeouts": sum(e.outcome == "timeout" for e in episodes),
        "mean_time_to_goal": float(np.mean(lengths)) if lengths else None,
    }
    if "grasp" in episodes[0].ever:
        result["grasps"] = sum(e.ever["grasp"] for e in episodes)
        result["grasp_rate"] = result["grasps"] / n
        result["early_releases"] = sum(early_release(e) for e in episodes)
    return result
