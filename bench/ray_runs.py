"""Training the benchmark's runs as Ray tasks, on a cluster whose machines share no disk.

    python -m bench.run --ray auto     # on a machine of a running cluster (ray start ...)
    python -m bench.run --ray local    # a Ray instance on this machine, for this call only

Each Ray task trains one iteration of one run. The driver, the machine that runs bench.run and
holds the cache, sends the task the files that resuming the run reads (common.run_files.
resume_reads: its manifest, metrics, optimizer state, the last and the best model_N.pth and every
dataset shard) through Ray's object store, where each shard is put once per call: a node that
trains the run's next iteration reads the shards it already holds from its own store. The task
writes them into a temporary folder on its worker, calls run_dagger on it (resume, stop_after the
next iteration) and returns every file that the iteration wrote or changed, with what it printed.
The driver writes those into the run's cache folder, each atomically and the manifest last,
appends the output to train.log, and submits the run's next iteration. So each iteration is in
the cache as soon as it has reached the driver: a task lost with its node is retried by Ray
from the same files, the run's last complete iteration (or from scratch before the first), and
an interrupted call resumes every run from there, with --ray or without.

A task asks for --threads-per-run CPUs, and a GPU with --device cuda, and trains with as many
torch threads (and OMP_NUM_THREADS), so that its weights are those that --jobs gives on one
machine. The shared packages and those of the tasks travel with the job (runtime_env py_modules):
each machine needs only the requirements installed. The driver keeps as many runs going as the cluster has room for,
so that the progress lines show the runs that train and not those that wait; Ray places the tasks.
"""

from __future__ import annotations

import importlib
import logging
import shutil
import tempfile
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import ray
import torch

from bench import cache
from bench.jobs import POLL_SECONDS, Failure, Job, Progress, log_header, usable_cores
from common.fileio import atomic_write_bytes
from common.native_output import redirected_output
from common.run_files import MANIFEST_FILE, moved_manifest, resume_reads
from common.task import load_task

RETRIES = 3  # tries of an iteration beyond the first whose worker or node died
MANIFEST = f"models/{MANIFEST_FILE}"  # the files of a run by their path in its folder: models/..., data/...


def _one_line(error: BaseException) -> str:
    """An error's type and the first line of its message."""
    return f"{type(error).__name__}: {str(error).strip()}".splitlines()[0][:200]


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


def train_iteration(job: Job, files: dict[str, Any], threads: int) -> Outcome:
    """Train the next iteration of a run in a temporary folder: the body of a Ray task.

    Args:
        job: the run.
        files: the run's files so far, by their path in its folder, as bytes or object refs.
        threads: torch threads.
    """
    torch.set_num_threads(threads)
    cfg = job.cfg
    with tempfile.TemporaryDirectory(prefix="dagger-run-") as tmp:
        run = Path(tmp) / job.folder.name  # named as in the cache, for the lines the run prints
        here = replace(cfg, models_dir=str(run / "models"), data_dir=str(run / "data"))
        sent = {name: data if isinstance(data, bytes) else ray.get(data) for name, data in files.items()}
        sent = {name: moved_manifest(data, here) if name == MANIFEST else data for name, data in sent.items()}
        for name, data in sent.items():
            atomic_write_bytes(run / name, data)
        done = cache.progress(here)[1]
        run.mkdir(exist_ok=True)
        log = run / cache.LOG_FILE
        log.write_bytes(log_header(job, done))
        start = time.perf_counter()
        error = None
        with redirected_output(log):
            try:
                cache.train(load_task(job.task), here, stop_after=done + 1)
            except Exception as e:  # any error of one run is reported, and the others go on
                traceback.print_exc()
                error = _one_line(e)
        seconds = time.perf_counter() - start
        written = {}
        if error is None:
            # Dot files are the run's lock and unfinished temporaries; its log, one folder up, comes apart.
            for path in sorted(run.glob("*/[!.]*")):
                name, data = str(path.relative_to(run)), path.read_bytes()
                if sent.get(name) != data:
                    written[name] = data
        return Outcome(written, log.read_bytes(), seconds, error)


@dataclass
class _Active:
    """A run that has an iteration on the cluster."""

    job: Job
    resumed_after: int  # its iterations complete when this call took it up
    done: int
    seconds: float = 0.0  # its tasks' training time so far
    shards: dict[str, Any] = field(default_factory=dict)  # data/... -> its object ref: a shard never changes

    def files(self) -> dict[str, Any]:
        """What resuming the run reads, by path in its folder: the shards as object refs, put once each."""
        folder = self.job.folder
        names = [str(path.relative_to(folder)) for path in resume_reads(Path(self.job.cfg.models_dir), folder / "data")]
        for name in names:
            if name.startswith("data/") and name not in self.shards:
                self.shards[name] = ray.put((folder / name).read_bytes())
        return {name: self.shards.get(name) or (folder / name).read_bytes() for name in names}

    def keep(self, outcome: Outcome) -> None:
        """Write an iteration's files into the run's cache folder, the manifest last, and its output into train.log."""
        folder = self.job.folder
        folder.mkdir(parents=True, exist_ok=True)
        with self.job.log.open("ab") as log:
            log.write(outcome.log)
        for name in sorted(outcome.files, key=lambda n: n == MANIFEST):
            data = outcome.files[name]
            atomic_write_bytes(folder / name, moved_manifest(data, self.job.cfg) if name == MANIFEST else data)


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


def _connect(address: str, threads: int, tasks: set[str]) -> None:
    """Join the cluster at `address` (auto, HOST:PORT), or start one on this machine for `local`."""
    # A local instance has room for one task at least, however many threads it asks for.
    local = {"num_cpus": max(usable_cores(), threads), "include_dashboard": False}
    ray.init(
        **(local if address == "local" else {"address": address}),
        runtime_env={
            "py_modules": [importlib.import_module(name) for name in sorted({"common", "bench", *tasks})],
            "env_vars": {"OMP_NUM_THREADS": str(threads)},
        },
        log_to_driver=False,  # a run's output goes to its train.log, not between the progress lines
        logging_level=logging.WARNING,
    )


def _start(job: Job, progress: Progress) -> _Active:
    """A job about to train its next iteration; one whose folder holds another run's files, or none, starts anew."""
    same, done = cache.progress(job.cfg)
    if not same:
        for sub in ("models", "data"):
            if (job.folder / sub).exists():
                shutil.rmtree(job.folder / sub)
    progress.start(job, done)
    return _Active(job, done, done)


def _outcome(ref: Any, active: _Active) -> tuple[Any, str | None]:
    """What the Ray task `ref` returned for `active` (its files kept), and why it failed, or None."""
    try:
        outcome = ray.get(ref)
    except ray.exceptions.RayError as e:  # its worker or node died, every try
        return None, _one_line(e)
    active.keep(outcome)
    return outcome, outcome.error


def run_on_ray(jobs: list[Job], progress: Progress, address: str, threads: int) -> list[Failure]:
    """Train the jobs on a Ray cluster, one task per iteration; a bench.jobs `Runner`.

    Args:
        jobs: the runs, started in this order.
        progress: told of every start, iteration and end.
        address: the cluster: auto, HOST:PORT, or local.
        threads: CPUs and torch threads of each task.

    Returns:
        The jobs that failed. An interrupted call leaves the others resumable.
    """
    _connect(address, threads, {job.task for job in jobs})
    try:
        remote = ray.remote(max_retries=RETRIES)(train_iteration)
        waiting, running, failures = list(jobs), {}, []

        def submit(active: _Active) -> None:
            task = remote.options(num_cpus=threads, num_gpus=_gpus(active.job))
            running[task.remote(active.job, active.files(), threads)] = active

        while waiting or running:
            while waiting and len(running) < _room(threads, _gpus(waiting[0])):
                submit(_start(waiting.pop(0), progress))
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_SECONDS)
            for ref in ready:
                active = running.pop(ref)
                outcome, reason = _outcome(ref, active)
                if reason is None:
                    active.done += 1
                    active.seconds += outcome.seconds
                    progress.advance(active.job, active.done)
                    if active.done < active.job.cfg.iterations:
                        submit(active)
                        continue
                    cache.write_timing(active.job.cfg, active.seconds, active.resumed_after)
                else:
                    failures.append(Failure(active.job, reason))
                progress.end(active.job, reason)
        return failures
    finally:
        ray.shutdown()
