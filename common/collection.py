"""One iteration's collection: who plays, who labels, and what goes into D.

Whoever acts (the expert, the student, their beta-mixture, or a person), every stored label is
the expert's action on the stored image's state. Who acts at each step, and which steps are
labelled, is the gate's to say (common/gates.py).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from common.dataset import DatasetError, load_shard
from common.gates import Gate, NoGate, RobotGate, StopCollection, make_gate
from common.human import PersonGate, ScriptedPerson, TeachingWindow, open_window
from common.minari_io import demonstrations_of, read_dataset
from common.rollout import Actor, policy_actor
from common.settings import MIN_FIRST_SAMPLES, DaggerConfig, TaskKwargs
from common.story import StoryRecorder, counts
from common.task import Expert, Task

COLLECTION_SEED = 10_000_000  # collection episodes' seeds are drawn at or above it (see common/dagger.py)
# Under --labels expert a collection stores only the steps the expert drives, which grow rare as the
# student learns: it ends after this many times its labelled steps have been played, labelled or not.
# The first iteration plays until it has its labels, since D must hold some to train on.
PLAY_LIMIT = 10


# What an iteration of demonstrations counts: no step played, the expert's data throughout.
DEMONSTRATED = {"expert_share": 1.0, "env_steps": 0, "takeovers": 0, "phases": {}, "expert_steps": 0}


@dataclass(frozen=True)
class Collected:
    """What one iteration's collection stored, and how it went; its counts are read off its story.

    Attributes:
        images: (n, C, H, W) uint8.
        labels: (n, A) float32: the expert's action on each image's state.
        stopped: the gate ended the collection before its labels were all stored (StopCollection).
        story: each sample's story (common/story.py); None for demonstrations without one.
        demonstrated: the samples are demonstrations (--demos), not played in this run.
        requests, risky_requests: the times the robot asked for help (--ask-rate), and of those the times its
            risk head asked (--risk-head).
    """

    images: np.ndarray
    labels: np.ndarray
    stopped: bool
    story: dict[str, Any] | None
    demonstrated: bool = False
    requests: int = 0
    risky_requests: int = 0

    @functools.cached_property
    def counted(self) -> dict[str, Any]:
        """story.counts: the expert's share of the steps played, the steps, the takeovers, the samples per
        expert phase and the steps the expert drove alone."""
        return dict(DEMONSTRATED) if self.demonstrated else counts(self.story)

    @property
    def expert_share(self) -> float:
        return self.counted["expert_share"]

    @property
    def env_steps(self) -> int:
        return self.counted["env_steps"]

    @property
    def takeovers(self) -> int:
        return self.counted["takeovers"]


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
    expert_name: str = "expert",
    play_limit: float = math.inf,
) -> Collected:
    """Store `steps` labelled steps of pi_i = beta pi* + (1 - beta) pi_hat, restarting episodes as they end.

    Args:
        env, expert: the task's env and expert, which labels every state and acts with weight (`mixing`
            "blend") or probability ("switch") `beta`, beside `act`, the student (not called when beta >= 1).
        steps, play_limit: how many labelled steps to store, unless `play_limit` env steps come first.
        rng: draws episode seeds, the switch coin and the noise.
        noise: if > 0, the std of Gaussian noise on the executed action, relative to its bound, so that
            D also holds states off the expert's path (as in DART, Laskey et al. 2017).
        gate: who acts at each step, and whether it is labelled (common/gates.py); default: the mixture, always.
        expert_name: who the expert is in the story, "expert" or "person".
    """
    gate = gate or NoGate()
    recorder = StoryRecorder(getattr(expert, "phase", None), expert_name)
    obs, info = _reset(env, gate, rng, recorder)
    played = 0
    while len(recorder.images) < steps and played < play_limit:
        a_hat, w = _student(act, obs, info, beta=beta, mixing=mixing, rng=rng)  # first: a person sees it ask
        a_star = expert(info)
        action = _mixed(a_star, a_hat, w, mixing)
        try:
            turn = gate(action, a_star)
        except StopCollection:
            return _collected(env, recorder, beta, stopped=True)
        if turn.expert_acts:
            action, w = a_star, 1.0
        if turn.labelled:
            recorder.sample(obs, a_star, info)
        if noise > 0:  # on the executed action, never on the label
            action = action + rng.normal(0.0, noise, size=action.shape) * env.action_space.high
        obs, reward, terminated, truncated, info = env.step(action)
        played += 1
        recorder.record(turn, w, (action, obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = _reset(env, gate, rng, recorder)
    return _collected(env, recorder, beta, stopped=False)


def _reset(
    env: gym.Env, gate: Gate, rng: np.random.Generator, recorder: StoryRecorder
) -> tuple[np.ndarray, dict[str, Any]]:
    """Start a collection episode of a seed drawn from `rng`, telling the gate and the story."""
    seed = int(rng.integers(COLLECTION_SEED, 2**31 - 1))
    gate.reset(seed)
    recorder.reset(seed)
    return env.reset(seed=seed)


def _collected(env: gym.Env, recorder: StoryRecorder, beta: float, stopped: bool) -> Collected:
    """The collection's samples as arrays of the env's shapes, with their story."""
    shape, width = env.observation_space.shape, env.action_space.shape
    images, labels = recorder.images, recorder.labels
    return Collected(
        np.stack(images) if images else np.empty((0, *shape), np.uint8),
        np.stack(labels).astype(np.float32) if labels else np.empty((0, *width), np.float32),
        stopped,
        recorder.story(shape, width[0], beta),
    )


def _student(
    act: Actor | None, obs: np.ndarray, info: dict[str, Any], *, beta: float, mixing: str, rng: np.random.Generator
) -> tuple[np.ndarray | None, float]:
    """The student's part in pi_i's action at this state: its action (None where the expert acts alone), and
    the expert's weight in pi_i's action."""
    if beta >= 1.0:
        return None, 1.0
    if mixing == "switch":
        w = float(rng.random() < beta)
        return (None if w else act(obs, info)), w
    return act(obs, info), beta


def _mixed(a_star: np.ndarray, a_hat: np.ndarray | None, w: float, mixing: str) -> np.ndarray:
    """pi_i's action: the expert's `a_star` and the student's `a_hat` mixed by the expert's weight `w`."""
    if a_hat is None:
        return a_star
    return a_hat if mixing == "switch" else w * a_star + (1.0 - w) * a_hat


def demonstrations(path: str, task: Task, env: gym.Env) -> Collected:
    """`task`'s demonstrations as one iteration's collection: a shard (any run's, e.g. a person's), or a
    Minari dataset (a folder, or an id in the Minari root) of the task's spaces."""
    space = env.action_space
    if Path(path).is_file():
        shard = load_shard(
            path, task.name, env.observation_space.shape, space.shape[0], action_bounds=(space.low, space.high)
        )
        images, labels, story = shard["images"], shard["actions"], shard["story"]
    else:
        images, labels, story = demonstrations_of(read_dataset(path), path, env)
    if len(images) < MIN_FIRST_SAMPLES:
        raise DatasetError(
            f"{path}: {len(images)} demonstration(s); iteration 1 needs {MIN_FIRST_SAMPLES} or more to train on"
        )
    return Collected(images, labels, False, story, demonstrated=True)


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
        robot: the robot's gate, which asks for help where the student's heads disagree (--ask-rate).
    """

    env: gym.Env
    expert: Expert
    gate: Gate
    cfg: DaggerConfig
    demos: Collected | None = None
    window: TeachingWindow | None = None
    robot: RobotGate | None = None

    def collect(
        self, iteration: int, policy: nn.Module, device: torch.device, beta: float, rng: np.random.Generator
    ) -> Collected:
        """Iteration `iteration`'s labelled steps: the student `policy` and the expert mixed with weight `beta`."""
        if iteration == 1 and self.demos is not None:
            return self.demos
        if self.window is not None:
            self.window.begin(iteration)
        if self.robot is not None:
            self.robot.start()
        act = policy_actor(policy, device, self.robot.observe if self.robot is not None else None)
        cfg = self.cfg
        limited = cfg.labels == "expert" and iteration > 1
        collected = collect(
            self.env,
            self.expert,
            act,
            beta=beta,
            mixing=cfg.mixing,
            steps=cfg.steps_per_iter,
            rng=rng,
            noise=cfg.explore_noise,
            gate=self.gate,
            expert_name="expert" if self.window is None else "person",
            play_limit=PLAY_LIMIT * cfg.steps_per_iter if limited else math.inf,
        )
        if self.robot is None:
            return collected
        return dataclasses.replace(collected, requests=self.robot.requests, risky_requests=self.robot.risky_requests)


def open_teacher(task: Task, cfg: DaggerConfig, kwargs: TaskKwargs, env: gym.Env, run: contextlib.ExitStack) -> Teacher:
    """The run's teacher: the task's expert in `env`, or a person's window, closed when `run` ends.

    Demonstrations (--demos) are read here, before any file of the run is written.
    """
    demos = demonstrations(cfg.demos, task, env) if cfg.demos else None
    if cfg.expert == "privileged":
        expert, bound = task.make_expert(env, **kwargs.expert), env.action_space.high
        robot = RobotGate(cfg.ask_rate, cfg.gate_hold, bound, risk=cfg.risk_head) if cfg.ask_rate else None
        return Teacher(env, expert, make_gate(cfg, bound, robot), cfg, demos, robot=robot)
    if task.teaching is None:
        raise ValueError(f"--expert {cfg.expert}: the task {task.name} declares no keys to teach it with")
    window = open_window(task.make_env, kwargs.env, task.teaching, cfg.fps, headless=cfg.expert == "scripted")
    run.callback(window.close)
    if cfg.expert == "scripted":
        window.before_step = ScriptedPerson(task.make_expert(window.env, **kwargs.expert))
    bound = env.action_space.high
    window.robot = RobotGate(cfg.ask_rate, cfg.gate_hold, bound, risk=cfg.risk_head) if cfg.ask_rate else None
    return Teacher(window, window.label, PersonGate(window), cfg, demos, window, window.robot)


def note_person_resume(cfg: DaggerConfig, done: int) -> None:
    """Say, on a resumed run, that a person's labels make it depend on more than its seed."""
    if done and cfg.expert != "privileged":
        tqdm.write("its labels came from a person: the iterations to come depend on them, not on --seed alone")
