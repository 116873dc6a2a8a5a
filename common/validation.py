"""Scoring each iteration's policy on the validation episodes, now or beside the next iteration.

A DAgger run hands every trained iteration to a validator and saves the iterations it gives
back, in order. The loop does not know which validator it has:

- `Validator` plays the episodes in the run's own env as soon as an iteration is submitted, so
  iteration i is saved before i + 1 begins.
- `BackgroundValidator` plays them in env processes (common/env_pool.py), from a thread holding
  a copy of the policy, while the next iteration collects and trains, so validation costs little
  wall time. It gives iteration i back once i + 1 has been submitted (or the run ends), so a run
  killed in between resumes after i - 1, and so does one that an error stops before i's
  validation has finished.
"""

from __future__ import annotations

import copy
import functools
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, NamedTuple

import gymnasium as gym
import torch
from torch import nn

from common.env_pool import EnvPool
from common.process import acting_threads, tune_thread
from common.rollout import Actor, evaluate, policy_actor, summarize
from common.task import Episode, Task

log = logging.getLogger(__name__)


# The validation of an iteration that --val-every passes over: no scores, no seconds.
UNSCORED: tuple[dict[str, Any], Any] = ({"success_rate": None, "mean_final_error": None}, None)


class Trained(NamedTuple):
    """An iteration trained but not saved yet: what saving it needs, and its validation to come."""

    row: dict[str, Any]  # its metrics row, without the validation's entries
    state: dict[str, torch.Tensor]  # the policy's weights, on the CPU
    optimizer_state: dict[str, Any]
    shard_digest: str
    validation: Future[tuple[dict[str, float], float]]  # (summary, seconds)

    @property
    def iteration(self) -> int:
        return self.row["iteration"]


def snapshot(policy: nn.Module, optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Copies of the weights (on the CPU) and the optimizer state, which the next iteration goes on changing."""
    state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    return state, copy.deepcopy(optimizer.state_dict())


def _validate(
    iteration: int, play: Callable[[Actor], list[Episode]], policy: nn.Module, device: torch.device
) -> tuple[dict[str, float], float]:
    """Play the validation episodes with `policy`; return their summary and the seconds they took."""
    log.debug("iteration %d: evaluate", iteration)
    tune_thread()  # per thread, and this may be another than training's
    start = time.perf_counter()
    scores = summarize(play(policy_actor(policy, device)))
    return scores, time.perf_counter() - start


class Validator:
    """Validates each submitted iteration at once, in the run's env.

    Args:
        env: the run's env.
        task: gives the error measures.
        seeds: the validation episodes' seeds.
        device: where the policy runs.
    """

    def __init__(self, env: gym.Env, task: Task, seeds: Sequence[int], device: torch.device) -> None:
        self.env, self.task, self.seeds, self.device = env, task, seeds, device
        self.waiting: list[Trained] = []

    def submit(
        self, row: dict[str, Any], policy: nn.Module, optimizer: torch.optim.Optimizer, shard_digest: str
    ) -> None:
        """Hand over a trained iteration: its row so far, its policy and optimizer, its shard's digest."""
        state, optimizer_state = snapshot(policy, optimizer)
        validation: Future[tuple[dict[str, float], float]] = Future()
        play = functools.partial(evaluate, self.env, self.task, seeds=self.seeds)
        with acting_threads():  # not in BackgroundValidator: its thread plays while another trains
            validation.set_result(_validate(row["iteration"], play, policy, self.device))
        self.waiting.append(Trained(row, state, optimizer_state, shard_digest, validation))

    def pass_over(
        self, row: dict[str, Any], policy: nn.Module, optimizer: torch.optim.Optimizer, shard_digest: str
    ) -> None:
        """Hand over a trained iteration that is not validated (--val-every): it is saved in its turn, unscored."""
        state, optimizer_state = snapshot(policy, optimizer)
        unscored: Future[tuple[dict[str, float], float]] = Future()
        unscored.set_result(UNSCORED)
        self.waiting.append(Trained(row, state, optimizer_state, shard_digest, unscored))

    def ready(self, last: bool) -> Iterator[Trained]:
        """The submitted iterations that are to be saved now, in order; `last`: no more will come."""
        while self.waiting:
            yield self.waiting.pop(0)

    def salvage(self) -> Iterator[Trained]:
        """After an error: the waiting iterations whose validation finished, in order, up to the first that did not."""
        yield from self.ready(last=True)

    def close(self) -> None:
        """Stop the validations still under way."""


class BackgroundValidator(Validator):
    """Validates in env processes from a thread, beside the next iteration (see the module docstring).

    Args:
        pool: the env processes.
        seeds: the validation episodes' seeds.
        device: where the policy copy runs.
    """

    def __init__(self, pool: EnvPool, seeds: Sequence[int], device: torch.device) -> None:
        self.pool, self.seeds, self.device = pool, seeds, device
        self.waiting = []
        self.thread = ThreadPoolExecutor(1, "validation")

    def submit(
        self, row: dict[str, Any], policy: nn.Module, optimizer: torch.optim.Optimizer, shard_digest: str
    ) -> None:
        play = functools.partial(self.pool.evaluate, seeds=self.seeds)
        state, optimizer_state = snapshot(policy, optimizer)
        validation = self.thread.submit(_validate, row["iteration"], play, copy.deepcopy(policy), self.device)
        self.waiting.append(Trained(row, state, optimizer_state, shard_digest, validation))

    def ready(self, last: bool) -> Iterator[Trained]:
        # All but the newest, whose validation plays while the next iteration trains.
        while len(self.waiting) > (0 if last else 1):
            yield self.waiting.pop(0)

    def salvage(self) -> Iterator[Trained]:
        self.thread.shutdown(cancel_futures=True)  # waits for the one under way
        while self.waiting and not (self.waiting[0].validation.cancelled() or self.waiting[0].validation.exception()):
            yield self.waiting.pop(0)

    def close(self) -> None:
        self.thread.shutdown(cancel_futures=True)
