"""The benchmark's evaluations: an actor on seeded episodes, each in an env of its own, side by side in processes.

An `Evaluation` names everything an evaluation depends on: the task and its settings, the driver
(the expert, or a checkpoint) and the seeds. `play` builds a fresh env and expert for it, so its
episodes do not depend on what the process played before (a franka_pick env keeps PyBullet
solver state across resets) nor on which process plays it. `play_all` plays a list of them in
--jobs worker processes (bench.jobs.Workers: those that trained the call's runs, where it trained
any), or in this one for --jobs 1, each process running torch with --threads-per-run threads as
training does (a CNN's outputs depend on the thread count in the last bits), and with the flush
of denormal floats off, whatever training set. So --jobs 1 and --jobs N give the same numbers
(tests/test_bench_jobs.py).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch

from bench.probes import Probe
from bench.tasks import TASKS
from common.checkpoint import load_policy
from common.rollout import Episode, evaluate, expert_actor, policy_actor, resolve_device

if TYPE_CHECKING:  # bench.jobs imports this module
    from bench.jobs import Workers


@dataclass(frozen=True)
class Evaluation:
    """One driver on a set of seeded episodes.

    Attributes:
        task: the task's name, a key of bench.tasks.TASKS.
        env: the env's keyword arguments (TaskKwargs.env).
        expert: the expert's keyword arguments (TaskKwargs.expert); the expert labels every state.
        model: the checkpoint that drives; "" lets the expert drive.
        seeds: one episode per seed, in this order.
        keep_states: keep every observation with the expert's label.
        device: torch device of the policy.
    """

    task: str
    env: dict[str, Any]
    expert: dict[str, Any]
    model: str
    seeds: tuple[int, ...]
    keep_states: bool = False
    device: str = "cpu"


class Played(NamedTuple):
    """What an evaluation measured.

    Attributes:
        episodes: one per seed.
        mse: the driver's mean squared error to the expert's labels, per action component.
        positions: the robot's (x, y) at every step, (steps, 2); empty when the task tracks none.
        images: with keep_states, every observation; else empty.
        labels: with keep_states, the expert's label of each; else empty.
    """

    episodes: list[Episode]
    mse: float
    positions: np.ndarray
    images: list[np.ndarray]
    labels: list[np.ndarray]


def play(evaluation: Evaluation) -> Played:
    """Play an evaluation in a fresh env, with a fresh expert."""
    # Training turns this on for its process (common/dagger.py), and a process that trained may
    # play next (bench.jobs.Workers): every evaluation plays with torch's default, off.
    torch.set_flush_denormal(False)
    spec = TASKS[evaluation.task]
    env = spec.task.make_env(**evaluation.env)
    try:
        expert = spec.task.make_expert(env, **evaluation.expert)
        if evaluation.model:
            device = resolve_device(evaluation.device)
            act = policy_actor(load_policy(Path(evaluation.model), spec.task)[0].to(device), device)
        else:
            act = expert_actor(expert)
        probe = Probe(act, expert, evaluation.keep_states, spec.position)
        episodes = evaluate(env, spec.task, probe, evaluation.seeds, flags=spec.flags)
    finally:
        env.close()
    return Played(episodes, probe.mse, np.array(probe.positions), probe.images, probe.labels)


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run torch in this process with `threads` threads for a while."""
    saved = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(saved)


def play_all(evaluations: list[Evaluation], workers: Workers) -> Iterator[Played]:
    """Play the evaluations in the worker processes, or here with their torch threads for 1 process or 1 evaluation.

    Args:
        evaluations: what to play; put the longest first, for the processes to end together.
        workers: the processes (bench.jobs.Workers), warm if they trained the runs.

    Yields:
        What each one measured, in the order given, as soon as it and those before it are done.
        Closing the iterator early (an error, Ctrl-C) ends the processes still playing.
    """
    if workers.parallel <= 1 or len(evaluations) <= 1:
        with torch_threads(workers.threads):
            for e in evaluations:
                yield play(e)
        return
    yield from workers.play(evaluations)
