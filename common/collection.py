"""One iteration's collection: who plays, who labels, and what goes into D.

Whoever acts (the expert, the student, their beta-mixture, or a person), every stored label is
the expert's action on the stored image's state. Who acts at each step, and which steps are
labelled, is the gate's to say (common/gates.py).
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from common.dataset import DatasetError, load_shard
from common.gates import Gate, NoGate, StopCollection, Turn, make_gate
from common.human import PersonGate, ScriptedPerson, TeachingWindow, open_window
from common.rollout import Actor
from common.settings import MIN_FIRST_SAMPLES, DaggerConfig, TaskKwargs
from common.task import Expert, Task

COLLECTION_SEED = 10_000_000  # collection episodes' seeds are drawn at or above it (see common/dagger.py)


class Collected(NamedTuple):
    """What one iteration's collection stored, and how it went."""

    images: np.ndarray  # (n, C, H, W) uint8
    labels: np.ndarray  # (n, A) float32: the expert's action on each image's state
    expert_share: float  # over the env steps: the expert's weight in the executed action, 1 while it took over
    env_steps: int  # steps played: n plus any unlabelled ones
    takeovers: int  # times the gate handed the expert the controls (Turn.takes_over; a roll-in counts once)
    phases: dict[str, int]  # stored samples per expert phase, for an expert with phase(info); else empty
    stopped: bool  # the gate ended the collection before `steps` labels (StopCollection)


def collect(
    env: gym.Env,
    expert: Expert,
    act: Actor | None,
    *,
    beta: float,
    mixing: str,
    steps: int,
    rng: np.random.Generator,
    noise: float = 0.0,
    gate: Gate | None = None,
) -> Collected:
    """Store `steps` labelled steps of pi_i = beta pi* + (1 - beta) pi_hat, restarting episodes as they end.

    Whoever acts, each stored label is the expert's action on the stored image's state.

    Args:
        env: the task's env.
        expert: labels every state, and acts with weight (blend) or probability (switch) beta.
        act: the current policy; never called when beta >= 1 (so None will do there).
        beta: the expert's weight.
        mixing: "blend" or "switch".
        steps: how many labelled steps to store.
        rng: draws episode seeds, the switch coin and the noise.
        noise: if > 0, the executed action (never the label) is perturbed by Gaussian noise of
            this standard deviation relative to the action bound, so that D also holds the states
            off the expert's path from which it recovers (as in DART, Laskey et al. 2017).
        gate: decides at each step whether the expert takes over from the mixture and whether
            the step is labelled (common/gates.py); default: never, and always.
    """
    gate = gate or NoGate()
    record = _Record(getattr(expert, "phase", None))
    obs, info = _reset(env, gate, rng)
    while len(record.images) < steps:
        a_star = expert(info)
        action, w = _mixture(a_star, act, obs, info, beta=beta, mixing=mixing, rng=rng)
        try:
            turn = gate(action, a_star)
        except StopCollection:
            return record.collected(env, stopped=True)
        if turn.expert_acts:
            action, w = a_star, 1.0
        record.step(turn, obs, a_star, info, w)
        if noise > 0:
            action = action + rng.normal(0.0, noise, size=action.shape) * env.action_space.high
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = _reset(env, gate, rng)
    return record.collected(env, stopped=False)


def _reset(env: gym.Env, gate: Gate, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
    """Start a collection episode of a seed drawn from `rng`, telling the gate."""
    seed = int(rng.integers(COLLECTION_SEED, 2**31 - 1))
    gate.reset(seed)
    return env.reset(seed=seed)


class _Record:
    """What a collection stored and played so far.

    Args:
        phase_of: the expert's phase(info), to count the stored samples per phase; None counts none.
    """

    def __init__(self, phase_of: Callable[[dict[str, Any]], Enum] | None) -> None:
        self.phase_of = phase_of
        self.images: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.phases: Counter[str] = Counter()
        self.share, self.played, self.takeovers = 0.0, 0, 0

    def step(self, turn: Turn, obs: np.ndarray, a_star: np.ndarray, info: dict[str, Any], weight: float) -> None:
        """Take in a step played on `turn`, whose executed action had the expert's weight `weight`."""
        self.takeovers += turn.takes_over
        if turn.labelled:
            self.images.append(obs)
            self.labels.append(a_star)
            if self.phase_of is not None:
                self.phases[self.phase_of(info).value] += 1
        self.share += weight
        self.played += 1

    def collected(self, env: gym.Env, stopped: bool) -> Collected:
        """The collection so far, as arrays of the env's shapes."""
        shape, width = env.observation_space.shape, env.action_space.shape
        return Collected(
            np.stack(self.images) if self.images else np.empty((0, *shape), np.uint8),
            np.stack(self.labels).astype(np.float32) if self.labels else np.empty((0, *width), np.float32),
            self.share / max(self.played, 1),
            self.played,
            self.takeovers,
            dict(self.phases),
            stopped,
        )


def _mixture(
    a_star: np.ndarray,
    act: Actor | None,
    obs: np.ndarray,
    info: dict[str, Any],
    *,
    beta: float,
    mixing: str,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """pi_i's action at a state where the expert would take `a_star`, and the expert's weight in it."""
    if beta >= 1.0:
        return a_star, 1.0
    if mixing == "switch":
        w = float(rng.random() < beta)
        return (a_star if w else act(obs, info)), w
    return beta * a_star + (1.0 - beta) * act(obs, info), beta


def demonstrations(path: str, task: Task, env: gym.Env) -> Collected:
    """A shard of `task`'s demonstrations (any run's, e.g. a person's) as one iteration's collection."""
    space = env.action_space
    shard = load_shard(
        path, task.name, env.observation_space.shape, space.shape[0], action_bounds=(space.low, space.high)
    )
    images, labels = shard["images"], shard["actions"]
    if len(images) < MIN_FIRST_SAMPLES:
        raise DatasetError(
            f"{path}: {len(images)} demonstration(s); iteration 1 needs {MIN_FIRST_SAMPLES} or more to train on"
        )
    return Collected(images, labels, expert_share=1.0, env_steps=0, takeovers=0, phases={}, stopped=False)


@dataclass
class Teacher:
    """Where a run collects and who labels: the task's expert in the run's env, or a person in a window.

    Attributes:
        env: the env collection plays in.
        expert: labels each state (a person's keys, for a person).
        gate: who acts at each step, and which steps are labelled.
        cfg: the run's settings (mixing, steps per iteration, noise).
        demos: iteration 1's data, when given as demonstrations (--demos).
        window: the person's window, if a person teaches.
    """

    env: gym.Env
    expert: Expert
    gate: Gate
    cfg: DaggerConfig
    demos: Collected | None = None
    window: TeachingWindow | None = None

    def collect(self, iteration: int, act: Actor, beta: float, rng: np.random.Generator) -> Collected:
        """Iteration `iteration`'s labelled steps: the student `act` and the expert mixed with weight `beta`."""
        if iteration == 1 and self.demos is not None:
            return self.demos
        if self.window is not None:
            self.window.begin(iteration)
        cfg = self.cfg
        return collect(
            self.env,
            self.expert,
            act,
            beta=beta,
            mixing=cfg.mixing,
            steps=cfg.steps_per_iter,
            rng=rng,
            noise=cfg.explore_noise,
            gate=self.gate,
        )


def open_teacher(task: Task, cfg: DaggerConfig, kwargs: TaskKwargs, env: gym.Env, run: contextlib.ExitStack) -> Teacher:
    """The run's teacher: the task's expert in `env`, or a person's window, closed when `run` ends.

    Demonstrations (--demos) are read here, before any file of the run is written.
    """
    demos = demonstrations(cfg.demos, task, env) if cfg.demos else None
    if cfg.expert == "privileged":
        expert = task.make_expert(env, **kwargs.expert)
        return Teacher(env, expert, make_gate(cfg, env.action_space.high), cfg, demos)
    if task.teaching is None:
        raise ValueError(f"--expert {cfg.expert}: the task {task.name} declares no keys to teach it with")
    window = open_window(task.make_env, kwargs.env, task.teaching, cfg.fps, headless=cfg.expert == "scripted")
    run.callback(window.close)
    if cfg.expert == "scripted":
        window.before_step = ScriptedPerson(task.make_expert(window.env, **kwargs.expert))
    return Teacher(window, window.label, PersonGate(window), cfg, demos, window)


def note_person_resume(cfg: DaggerConfig, done: int) -> None:
    """Say, on a resumed run, that a person's labels make it depend on more than its seed."""
    if done and cfg.expert != "privileged":
        tqdm.write("its labels came from a person: the iterations to come depend on them, not on --seed alone")
