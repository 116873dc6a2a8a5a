"""Every stored sample's story: who acted, what was executed, where it stood in its episode, how that ended.

Beside each image and label, a shard (common/dataset.py) holds one row of these columns:

- `episode`: the seed the episode was reset with (-1: not known, for imported data);
- `step`: the step within the episode, 0 for the observation of its reset;
- `actor`: who chose the executed action, an index into ACTORS: the expert alone (beta 1, a switch
  coin, a gate's takeover, a roll-in), the student alone (beta 0, a switch coin), their beta-mixture
  (blend), a person at the keys, or unknown (a dataset from elsewhere);
- `executed`: the action executed, noise included; the label is the expert's, whoever acted;
- `weight`: the expert's weight in the executed action (float64, as the collection sums it);
- `reward`, `terminated`, `truncated`: what the env returned for that step;
- `takes_over`: a takeover began at this step;
- `phase`: the expert's phase at this state, an index into the shard's `phases` (-1: none);
- `success`, `steps_left`: how the episode ended (1 or 0) and the steps from this one to its end
  (both -1 where the collection ended first).

Stored steps that follow one another in an episode form a segment; for each, the shard keeps the
observation after its last step (`segments`), so every segment can be rebuilt step by step, as a
Minari episode needs. Without a gate that skips labels, a segment is a whole episode (or its part
in this iteration). What the shard does not store, the steps no one labelled, it counts (`skipped`),
so `counts` gives the metrics of the collection from the shard alone.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from typing import Any

import numpy as np

ACTORS = ("expert", "student", "mixture", "person", "unknown")
UNKNOWN = -1
COLUMNS = {  # name -> dtype; `executed` has the action's width
    "episode": np.int64,
    "step": np.int32,
    "actor": np.uint8,
    "executed": np.float32,
    "weight": np.float64,
    "reward": np.float32,
    "terminated": np.bool_,
    "truncated": np.bool_,
    "takes_over": np.bool_,
    "phase": np.int8,
    "success": np.int8,
    "steps_left": np.int32,
}


def actor_of(weight: float, expert_acts: bool, expert: str) -> int:
    """The ACTORS index of a step whose executed action had the expert's `weight`; `expert` names who the expert is."""
    if expert_acts or weight == 1.0:
        return ACTORS.index(expert)
    return ACTORS.index("student" if weight == 0.0 else "mixture")


class StoryRecorder:
    """Builds a collection's story step by step (the module docstring says what it holds).

    Args:
        phase_of: the expert's phase(info), or None for an expert without phases.
        expert: who the expert is, "expert" or "person".
    """

    def __init__(self, phase_of: Callable[[dict[str, Any]], Enum] | None, expert: str = "expert") -> None:
        self.phase_of, self.expert = phase_of, expert
        self.images: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.rows: dict[str, list[Any]] = {name: [] for name in COLUMNS}
        self.phases: list[str] = []
        self.segment_last: list[int] = []
        self.segment_next: list[np.ndarray] = []
        self.skipped = {"steps": 0, "weight": 0.0, "takeovers": 0, "expert_steps": 0}
        self.seed, self.step_in_episode, self.episode_start = UNKNOWN, 0, 0
        self._next: np.ndarray | None = None  # the observation after the last stored step, while its segment is open
        self._phase = UNKNOWN  # of the state just stored

    def reset(self, seed: int) -> None:
        """An episode of `seed` begins."""
        self._close_segment()
        self.seed, self.step_in_episode, self.episode_start = seed, 0, len(self.rows["step"])

    def sample(self, obs: np.ndarray, label: np.ndarray, info: dict[str, Any]) -> None:
        """Store the image and the expert's label of the state about to be acted on, and its phase (read now:
        a phase may depend on what the expert has seen so far)."""
        self.images.append(obs)
        self.labels.append(label)
        self._phase = UNKNOWN
        if self.phase_of is not None:
            name = self.phase_of(info).value
            if name not in self.phases:
                self.phases.append(name)
            self._phase = self.phases.index(name)

    def record(self, turn: Any, weight: float, step: tuple[Any, ...]) -> None:
        """Take in a step played on `turn` (a gates.Turn; a labelled one was just stored by `sample`) whose
        executed action had the expert's `weight`; `step` is (executed action, next observation, reward,
        terminated, truncated, next info)."""
        executed, next_obs, reward, terminated, truncated, next_info = step
        if not turn.labelled:
            self._close_segment()
            self.skipped["steps"] += 1
            self.skipped["weight"] += weight
            self.skipped["takeovers"] += int(turn.takes_over)
            self.skipped["expert_steps"] += int(ACTORS[actor_of(weight, turn.expert_acts, self.expert)] == self.expert)
        else:
            row = {
                "episode": self.seed,
                "step": self.step_in_episode,
                "actor": actor_of(weight, turn.expert_acts, self.expert),
                "executed": executed,
                "weight": weight,
                "reward": reward,
                "terminated": terminated,
                "truncated": truncated,
                "takes_over": turn.takes_over,
                "phase": self._phase,
                "success": UNKNOWN,
                "steps_left": UNKNOWN,
            }
            for name, value in row.items():
                self.rows[name].append(value)
            self._next = next_obs
        self.step_in_episode += 1
        if terminated or truncated:
            self._close_segment()
            self._end_episode(bool(next_info.get("success", False)))

    def _close_segment(self) -> None:
        if self._next is not None:
            self.segment_last.append(len(self.rows["step"]) - 1)
            self.segment_next.append(self._next)
            self._next = None

    def _end_episode(self, success: bool) -> None:
        length = self.step_in_episode
        for k in range(self.episode_start, len(self.rows["step"])):
            self.rows["success"][k] = int(success)
            self.rows["steps_left"][k] = length - self.rows["step"][k]

    def story(self, observation_shape: tuple[int, ...], action_width: int, beta: float) -> dict[str, Any]:
        """The story so far, as a shard stores it; the open segment is closed (the collection ends here)."""
        self._close_segment()
        columns = {}
        for name, dtype in COLUMNS.items():
            values = np.array(self.rows[name], dtype=dtype)
            columns[name] = values.reshape(-1, action_width) if name == "executed" else values
        segments = {"last": np.array(self.segment_last, np.int64)}
        segments["next_observation"] = (
            np.stack(self.segment_next, dtype=np.uint8)
            if self.segment_next
            else np.empty((0, *observation_shape), np.uint8)
        )
        return {
            "columns": columns,
            "segments": segments,
            "phases": tuple(self.phases),
            "actors": ACTORS,
            "beta": float(beta),
            "skipped": {k: int(v) if k != "weight" else float(v) for k, v in self.skipped.items()},
        }


def failed_episodes(story: dict[str, Any] | None, n: int) -> np.ndarray:
    """Whether each of a shard's `n` samples is of an episode that failed: 1, 0 where it succeeded, -1 where
    unknown (its episode ran on after the collection, or the samples have no story)."""
    if story is None:
        return np.full(n, UNKNOWN, np.int8)
    success = story["columns"]["success"]
    return np.where(success == UNKNOWN, UNKNOWN, 1 - success).astype(np.int8)


def takeover_samples(story: dict[str, Any] | None, n: int) -> np.ndarray:
    """Which of a shard's `n` samples are the expert's takeovers: steps it (or a person) drove alone in
    an iteration where the student drove too (beta < 1). Demonstrations and stories unknown have none."""
    if story is None or story["beta"] >= 1.0:
        return np.zeros(n, bool)
    return np.isin(story["columns"]["actor"], [ACTORS.index("expert"), ACTORS.index("person")])


def counts(story: dict[str, Any]) -> dict[str, Any]:
    """What an iteration's metrics count, from its story: the expert's share of the env steps, the steps
    played, the takeovers, the stored samples per expert phase, and the expert's effort: its labels
    and the steps it drove alone."""
    columns, skipped = story["columns"], story["skipped"]
    drove = np.isin(columns["actor"], [ACTORS.index("expert"), ACTORS.index("person")])
    share = 0.0
    for weight in columns["weight"].tolist():  # in step order, as the collection summed it
        share += weight
    played = len(columns["weight"]) + skipped["steps"]
    phases = columns["phase"][columns["phase"] >= 0]
    return {
        "expert_share": (share + skipped["weight"]) / max(played, 1),
        "env_steps": played,
        "takeovers": int(columns["takes_over"].sum()) + skipped["takeovers"],
        "phases": {story["phases"][k]: int(n) for k, n in zip(*np.unique(phases, return_counts=True), strict=True)},
        "expert_labels": len(columns["weight"]),
        "expert_steps": int(drove.sum()) + skipped.get("expert_steps", 0),
    }
