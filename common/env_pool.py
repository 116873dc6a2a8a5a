"""Seeded episodes played side by side in K env processes, with the same results as one env.

Each worker process holds one env and runs reset and step on request; the caller's process holds
the actor. Episodes are seeded one by one, so where an env's episode depends on its seed alone,
as path2d's does, success counts and final errors equal those of `common.rollout.evaluate`
exactly (tests/test_env_pool.py). A franka_pick episode also depends, very slightly, on what its
env played before: PyBullet keeps solver state across resets. In the 20-iteration default run the
validation successes were the same in the run's own env and in 2 processes, and the mean final
errors differed in the last digits (docs/studies/side_by_side.md). The actor is called once per
observation, not on a batch: a CNN's output for an image in a batch differs from its output for
that image alone in the last bits, and a trajectory amplifies such
differences. What runs in parallel is the env: rendering and physics, which is most of an
evaluation's time on the Franka.

A DAgger run (common/dagger.py) plays an iteration's validation in the pool from a thread, while
the next iteration collects and trains in the caller's process.

Collection stays serial: its episode seeds, switch coins and noise come from one random stream
in step order, which parallel episodes would reorder.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np

from common.rollout import Actor, EpisodeTrace
from common.task import Episode, Task


def _serve(conn: Connection, make_env: Callable[..., gym.Env], env_kwargs: dict[str, Any]) -> None:
    """A worker: build the env, then answer ("reset", seed), ("step", action) and ("close", None)."""
    env = make_env(**env_kwargs)

    def frame() -> np.ndarray | None:
        return env.render() if env.render_mode == "rgb_array" else None

    try:
        while True:
            command, arg = conn.recv()
            if command == "reset":
                obs, info = env.reset(seed=arg)
                conn.send((obs, info, frame()))
            elif command == "step":
                obs, _, terminated, truncated, info = env.step(arg)
                conn.send((obs, info, frame(), terminated, truncated))
            else:
                break
    except (EOFError, KeyboardInterrupt):
        pass  # the caller went away or is stopping: nothing to report
    finally:
        env.close()


class EnvPool:
    """`num_envs` copies of a task's env, each in its own process.

    Args:
        task: the task; its make_env must be importable by name (a class or a module-level function).
        env_kwargs: how to build each env; with render_mode="rgb_array" every reset and step sends a frame.
        num_envs: how many processes.
    """

    def __init__(self, task: Task, env_kwargs: dict[str, Any], num_envs: int) -> None:
        self.task = task
        context = mp.get_context("spawn")  # fork would copy torch's threads and PyBullet's client
        self._conns: list[Connection] = []
        self._procs: list[mp.process.BaseProcess] = []
        for _ in range(num_envs):
            ours, theirs = context.Pipe()
            proc = context.Process(target=_serve, args=(theirs, task.make_env, env_kwargs), daemon=True)
            proc.start()
            theirs.close()
            self._conns.append(ours)
            self._procs.append(proc)

    def evaluate(
        self, act: Actor, seeds: Sequence[int], record: bool = False, flags: Sequence[str] = ()
    ) -> list[Episode]:
        """One episode per seed, as `common.rollout.evaluate` plays them (same arguments), in seed order."""
        pending = list(reversed([int(s) for s in seeds]))
        results: dict[int, Episode] = {}
        playing: dict[int, tuple[EpisodeTrace, np.ndarray, dict[str, Any]]] = {}  # worker -> trace, obs, info

        def start(worker: int) -> None:
            if not pending:
                return
            seed = pending.pop()
            self._conns[worker].send(("reset", seed))
            obs, info, frame = self._conns[worker].recv()
            playing[worker] = (EpisodeTrace(self.task, seed, info, frame, record, flags), obs, info)

        for worker in range(len(self._conns)):
            start(worker)
        order = {int(s): k for k, s in enumerate(seeds)}
        while playing:
            workers = sorted(playing)
            for worker in workers:  # each worker steps while the next action is computed
                _, obs, info = playing[worker]
                self._conns[worker].send(("step", act(obs, info)))
            for worker in workers:
                trace = playing[worker][0]
                obs, info, frame, terminated, truncated = self._conns[worker].recv()
                episode = trace.step(info, frame, terminated, truncated)
                if episode is None:
                    playing[worker] = (trace, obs, info)
                else:
                    results[order[episode.seed]] = episode
                    del playing[worker]
                    start(worker)
        return [results[k] for k in range(len(results))]

    def close(self) -> None:
        """Stop the workers."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass  # the worker has already ended
            conn.close()
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
        self._conns, self._procs = [], []

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
