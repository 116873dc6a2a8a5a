"""Training the benchmark's runs as Ray tasks, on a cluster whose machines share no disk.

    python -m bench.run --ray auto     # on a machine of a running cluster (ray start ...)
    python -m bench.run --ray local    # a Ray instance on this machine, for this call only

Each Ray task trains one iteration of one run. The driver, the machine that runs bench.run and
holds the cache, sends the task the files that resuming the run reads, as bytes: its manifest,
metrics, optimizer state, the last and the best model_N.pth and every dataset shard. The task
writes them into a temporary folder on its worker, calls run_dagger on it (resume, stop_after the
next iteration) and returns every file that the iteration wrote or changed, with what it printed.
The driver writes those into the run's cache folder, each atomically and the manifest last,
appends the output to train.log, and submits the run's next iteration. So each iteration is in
the cache as soon as it has reached the driver: a task lost with its node is retried by Ray
from the same files, the run's last complete iteration (or from scratch before the first), and
an interrupted call resumes every run from there, with --ray or without.

A task asks for --threads-per-run CPUs, and a GPU with --device cuda, and trains with as many
torch threads (and OMP_NUM_THREADS), so that its weights are those that --jobs gives on one
machine. The project's packages travel with the job (runtime_env py_modules): each machine needs
only the requirements installed. The driver keeps as many runs going as the cluster has room for,
so that the progress lines show the runs that train and not those that wait; Ray places the tasks.
"""

from __future__ import annotations

import importlib
import json
import logging
import shutil
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import ray
import torch

from bench import cache
from bench.jobs import POLL_SECONDS, Board, Failure, Job, one_line, train_here, usable_cores
from common.cli import PROJECT_PACKAGES
from common.dagger import DaggerConfig
from common.dataset import shard_path
from common.fileio import atomic_write_bytes
from common.run_files import MANIFEST_FILE, METRICS_FILE, OPTIMIZER_FILE

RETRIES = 3  # tries of an iteration beyond the first whose worker or node died
MANIFEST = f"models/{MANIFEST_FILE}"  # the files of a run by their path in its folder: models/..., data/...


def _relocated(manifest: bytes, cfg: DaggerConfig) -> bytes:
    """A run's manifest with its folders set to `cfg`'s, so that the run resumes where it now lies."""
    content = json.loads(manifest)
    content["config"] |= {"models_dir": cfg.models_dir, "data_dir": cfg.data_dir}
    return json.dumps(content, indent=2).encode()


def _resume_files(cfg: DaggerConfig) -> dict[str, bytes]:
    """The files of the run in `cfg`'s cache folder that resuming it reads; none for a run to start anew."""
    same, done = cache.progress(cfg)
    if not same:
        return {}
    folder = cache.folder(cfg)
    manifest = (folder / MANIFEST).read_bytes()
    names = [MANIFEST]
    if done:
        best = json.loads(manifest)["best_iteration"]
        names += [f"models/{n}" for n in (METRICS_FILE, OPTIMIZER_FILE, f"model_{done}.pth", f"model_{best}.pth")]
        names += [str(shard_path("data", i)) for i in range(1, done + 1)]
    return {name: (folder / name).read_bytes() for name in dict.fromkeys(names)}


class Outcome(NamedTuple):
    """What one Ray task returns.

    Attributes:
        files: the files the iteration wrote or changed, by their path in the run's folder.
        log: what it printed.
        seconds: how long it trained.
        error: None, or why it failed, on one line.
    """

    files: dict[str, bytes]
    log: bytes
    seconds: float
    error: str | None


def train_iteration(task: str, cfg: DaggerConfig, files: dict[str, bytes], threads: int) -> Outcome:
    """Train the next iteration of a run in a temporary folder: the body of a Ray task.

    Args:
        task: the task's name.
        cfg: the run's settings.
        files: the run's files so far (`_resume_files`).
        threads: torch threads.
    """
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory(prefix="dagger-run-") as tmp:
        run = Path(tmp) / cache.folder(cfg).name  # named as in the cache, for the lines the run prints
        here = replace(cfg, models_dir=str(run / "models"), data_dir=str(run / "data"))
        sent = {name: _relocated(data, here) if name == MANIFEST else data for name, data in files.items()}
        for name, data in sent.items():
            atomic_write_bytes(run / name, data)
        done = cache.progress(here)[1]
        start = time.perf_counter()
        error = train_here(task, here, stop_after=done + 1)
        seconds = time.perf_counter() - start
        written = {}
        if error is None:
            # Dot files are the run's lock and unfinished temporaries; its log, one folder up, comes apart.
            for path in sorted(run.glob("*/[!.]*")):
                name, data = str(path.relative_to(run)), path.read_bytes()
                if sent.get(name) != data:
                    written[name] = data
        return Outcome(written, (run / cache.LOG_FILE).read_bytes(), seconds, error)


@dataclass
class _Active:
    """A run that has an iteration on the cluster."""

    job: Job
    resumed_after: int  # its iterations complete when this call took it up
    done: int
    seconds: float = 0.0  # its tasks' training time so far


def _keep(active: _Active, outcome: Outcome) -> None:
    """Write an iteration's files into the run's cache folder, the manifest last, and its output into train.log."""
    folder = active.job.folder
    folder.mkdir(parents=True, exist_ok=True)
    with active.job.log.open("ab") as log:
        log.write(outcome.log)
    for name in sorted(outcome.files, key=lambda n: n == MANIFEST):
        data = outcome.files[name]
        atomic_write_bytes(folder / name, _relocated(data, active.job.cfg) if name == MANIFEST else data)


def _gpus(job: Job) -> int:
    """The GPUs that a task of `job` asks for."""
    return 1 if job.cfg.device.startswith("cuda") else 0


def _room(threads: int, gpus: int) -> int:
    """How many runs the cluster can train at once now (nodes may join or leave)."""
    resources = ray.cluster_resources()
    room = int(resources.get("CPU", 0) // threads)
    if gpus:
        room = min(room, int(resources.get("GPU", 0)))
    return max(1, room)


def _connect(address: str, threads: int) -> None:
    """Join the cluster at `address` (auto, HOST:PORT), or start one on this machine for `local`."""
    # A local instance has room for one task at least, however many threads it asks for.
    local = {"num_cpus": max(usable_cores(), threads), "include_dashboard": False}
    ray.init(
        **(local if address == "local" else {"address": address}),
        runtime_env={
            "py_modules": [importlib.import_module(name) for name in PROJECT_PACKAGES],
            "env_vars": {"OMP_NUM_THREADS": str(threads)},
        },
        log_to_driver=False,  # a run's output goes to its train.log, not between the progress lines
        logging_level=logging.WARNING,
    )


def run_on_ray(jobs: list[Job], board: Board, address: str, threads: int) -> list[Failure]:
    """Train the jobs on a Ray cluster, one task per iteration.

    Args:
        jobs: the runs, started in this order.
        board: told of every start, iteration and end.
        address: the cluster: auto, HOST:PORT, or local.
        threads: CPUs and torch threads of each task.

    Returns:
        The jobs that failed. An interrupted call leaves the others resumable.
    """
    _connect(address, threads)
    try:
        remote = ray.remote(max_retries=RETRIES)(train_iteration)
        waiting, running, failures = list(jobs), {}, []

        def submit(active: _Active) -> None:
            task = remote.options(num_cpus=threads, num_gpus=_gpus(active.job))
            running[task.remote(active.job.task, active.job.cfg, _resume_files(active.job.cfg), threads)] = active

        while waiting or running:
            while waiting and len(running) < _room(threads, _gpus(waiting[0])):
                job = waiting.pop(0)
                same, done = cache.progress(job.cfg)
                if not same:  # another run's files, or none: it starts anew
                    for sub in ("models", "data"):
                        if (job.folder / sub).exists():
                            shutil.rmtree(job.folder / sub)
                board.start(job, done)
                submit(_Active(job, done, done))
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_SECONDS)
            for ref in ready:
                active = running.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as e:  # its worker or node died, every try
                    reason = one_line(e)
                else:
                    _keep(active, outcome)
                    reason = outcome.error
                if reason is None:
                    active.done += 1
                    active.seconds += outcome.seconds
                    board.advance(active.job, active.done)
                    if active.done < active.job.cfg.iterations:
                        submit(active)
                        continue
                    cache.write_timing(active.job.cfg, active.seconds, active.resumed_after)
                else:
                    failures.append(Failure(active.job, reason))
                board.end(active.job, reason)
            board.redraw()
        return failures
    finally:
        ray.shutdown()
