"""The benchmark's evaluations: an actor on seeded episodes, each in an env of its own, side by side in processes.

An `Evaluation` names everything an evaluation depends on: the task and its settings, the driver
(the expert, or a checkpoint) and the seeds. `play` builds a fresh env and expert for it, so its
episodes do not depend on what the process played before (a franka_pick env keeps PyBullet
solver state across resets) nor on which process plays it. `play_all` plays a list of them in
--jobs processes of a concurrent.futures.ProcessPoolExecutor, or in this one for --jobs 1, each
process running torch with --threads-per-run threads as training does (a CNN's outputs depend on
the thread count in the last bits), and with the flush of denormal floats off. So --jobs 1 and
--jobs N give the same numbers (tests/test_bench_jobs.py).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from bench.probes import Probe
from common.checkpoint import load_policy
from common.native_output import redirected_output
from common.process import torch_threads
from common.rollout import evaluate, expert_actor, policy_actor, resolve_device
from common.task import Episode, load_task


@dataclass(frozen=True)
class Evaluation:
    """One driver on a set of seeded episodes.

    Attributes:
        task: the task's name (common.task.load_task).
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
    # Training turns this on for its process (common/process.py): every evaluation plays with
    # torch's default, off, in whatever process it plays.
    torch.set_flush_denormal(False)
    task = load_task(evaluation.task)
    env = task.make_env(**evaluation.env)
    try:
        expert = task.make_expert(env, **evaluation.expert)
        if evaluation.model:
            device = resolve_device(evaluation.device)
            act = policy_actor(load_policy(Path(evaluation.model), task)[0].to(device), device)
        else:
            act = expert_actor(expert)
        probe = Probe(act, expert, evaluation.keep_states, task.position)
        episodes = evaluate(env, task, probe, evaluation.seeds, flags=task.flags)
    finally:
        env.close()
    return Played(episodes, probe.mse, np.array(probe.positions), probe.images, probe.labels)


class WorkerDied(ChildProcessError):  # an OSError, so that the scripts end on it with one line
    """An evaluation's process ended before answering."""


def _play_quietly(evaluation: Evaluation) -> Played:
    """`play`, in a pool's process: PyBullet's banner at every connect would break the progress lines."""
    with redirected_output():
        return play(evaluation)


def play_all(evaluations: list[Evaluation], processes: int, threads: int) -> Iterator[Played]:
    """Play the evaluations in `processes` processes, or here for 1 process or 1 evaluation, with `threads` threads.

    Args:
        evaluations: what to play; put the longest first, for the processes to end together.
        processes: at most this many at once.
        threads: torch threads of each.

    Yields:
        What each one measured, in the order given, as soon as it and those before it are done.

    Raises:
        What an evaluation raised, or WorkerDied. Either way, or when the iterator is closed early
        (an error, Ctrl-C), the processes still playing are ended.
    """
    if processes <= 1 or len(evaluations) <= 1:
        with torch_threads(threads):
            for e in evaluations:
                yield play(e)
        return
    before = set(multiprocessing.active_children())
    # spawn: a forked copy of a process that ran torch's thread pool may hang in it.
    pool = ProcessPoolExecutor(
        min(processes, len(evaluations)), multiprocessing.get_context("spawn"), torch.set_num_threads, (threads,)
    )
    try:
        futures = [pool.submit(_play_quietly, e) for e in evaluations]
        for evaluation, future in zip(evaluations, futures, strict=True):
            try:
                played = future.result()
            except BrokenProcessPool:
                raise WorkerDied(f"evaluation of {evaluation.model or 'the expert'}: its process died") from None
            yield played
    except BaseException:  # an error, or the caller closed the iterator early
        pool.shutdown(wait=False, cancel_futures=True)
        for process in set(multiprocessing.active_children()) - before:  # the pool's, still playing
            process.terminate()
        raise
    pool.shutdown()
