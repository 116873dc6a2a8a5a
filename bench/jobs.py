"""Training the benchmark's runs: each one its task's own training command, side by side, with one progress bar.

bench.run plans every run a call needs, a `Job` placed in its cache folder (bench/cache.py), and
`train_all` hands those that the cache does not hold complete to a runner. `train_locally` is the
runner of this machine: --jobs runs at once, each a subprocess of the task's documented training
command (`python -m path2d.dagger_path2d` with the run's flags and --resume), with
OMP_NUM_THREADS, and so torch's thread count, set to --threads-per-run, and with its output
appended to WORK_DIR/TASK/NAME/train.log. torch's float sums depend on the thread count, so a
run's weights depend on it and not on how many runs train beside it. bench/ray_runs.py is the
other runner. Both tell one `Progress` of each start, iteration and end; a run's progress is read
from its manifest, which training rewrites atomically after every iteration, so an interrupted
call leaves every run resumable.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, fields, replace
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple, TextIO

from tqdm import tqdm

from bench import cache
from common.cli import parse_config
from common.settings import DaggerConfig
from common.task import ROOT, load_task

POLL_SECONDS = 0.5


@dataclass(frozen=True, eq=False)  # each job is itself: a key of the runners' tables
class Job:
    """One training run of the benchmark.

    Attributes:
        task: the task's name (common.task.load_task).
        label: what the comparison calls it (a method, a point of the beta sweep).
        cfg: its settings, placed in its cache folder (bench.cache.place).
    """

    task: str
    label: str
    cfg: DaggerConfig

    @property
    def title(self) -> str:
        """How progress lines and errors name it."""
        return f"{self.task} {self.label} seed {self.cfg.seed}"

    @property
    def folder(self) -> Path:
        """Its cache folder."""
        return cache.folder(self.cfg)

    @property
    def log(self) -> Path:
        """The file its training's output goes to."""
        return self.folder / cache.LOG_FILE


class Failure(NamedTuple):
    """A job that did not complete, and why, on one line."""

    job: Job
    reason: str


class TrainingError(RuntimeError):
    """Some runs failed; the others were trained."""


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _clock(seconds: float) -> str:
    """A duration as m:ss or h:mm:ss."""
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class Progress:
    """What the runners tell of the runs they train: a line per start and end, and a bar of the iterations.

    On a terminal the iteration lines give way to a tqdm bar of every run's iterations; elsewhere
    a line is printed when a run starts, completes an iteration or ends. Runners may call it from
    several threads.

    Args:
        jobs: the runs to train.
        stream: where the lines go.
    """

    def __init__(self, jobs: list[Job], stream: TextIO) -> None:
        self.stream, self.tty, self.runs = stream, stream.isatty(), len(jobs)
        left = sum(j.cfg.iterations - cache.progress(j.cfg)[1] for j in jobs)  # iterations still to train
        self.bar = tqdm(total=left, desc="iterations", file=stream, disable=not self.tty, dynamic_ncols=True)
        self.ended = self.failed = 0
        self.start_time = time.monotonic()
        self._done: dict[Job, int] = {}
        self._since: dict[Job, float] = {}
        self._lock = threading.Lock()

    def start(self, job: Job, done: int) -> None:
        """`job` starts, with `done` iterations already complete."""
        with self._lock:
            self._done[job], self._since[job] = done, time.monotonic()
            resuming = f", resuming after iteration {done}" if done else ""
            self._say(f"{job.title}: training {job.folder.name}{resuming}")

    def advance(self, job: Job, done: int) -> None:
        """`job` has completed `done` iterations."""
        with self._lock:
            if done > self._done[job]:
                self.bar.update(done - self._done[job])
                self._done[job] = done
                if not self.tty:
                    self._say(f"{job.title}: iteration {done}/{job.cfg.iterations}")

    def end(self, job: Job, reason: str | None = None) -> None:
        """`job` completed, or failed for `reason`."""
        with self._lock:
            self.ended += 1
            elapsed = _clock(time.monotonic() - self._since.pop(job))
            if reason is None:
                self._say(f"{job.title}: done in {elapsed}; {self.ended - self.failed}/{self.runs} runs done")
            else:
                self.failed += 1
                self._say(f"{job.title}: FAILED ({reason}); its log: {job.log}")

    def close(self) -> None:
        """End the bar with the total."""
        self.bar.close()
        elapsed = _clock(time.monotonic() - self.start_time)
        print(f"{self.ended - self.failed}/{self.runs} runs done, {self.failed} failed in {elapsed}", file=self.stream)

    def _say(self, line: str) -> None:
        if self.tty:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)


Runner = Callable[[list[Job], Progress], list[Failure]]
"""Trains the jobs, telling the progress; returns those that failed."""


def train_all(jobs: list[Job], runner: Runner) -> None:
    """Train with `runner` the jobs that the cache does not hold complete, each folder once; show progress on stdout.

    Raises:
        TrainingError: naming the runs that failed and their logs, once the others are trained.
    """
    todo = {}
    for job in jobs:
        if job.folder not in todo and cache.progress(job.cfg) != (True, job.cfg.iterations):
            todo[job.folder] = job
    if not todo:
        return
    progress = Progress(list(todo.values()), sys.stdout)
    try:
        failures = runner(list(todo.values()), progress)
    finally:
        progress.close()
    if failures:
        named = "; ".join(f"{f.job.title} ({f.reason}, log {f.job.log})" for f in failures)
        raise TrainingError(f"{len(failures)} of {len(todo)} training runs failed: {named}")


def command_flags(cfg: DaggerConfig) -> list[str]:
    """The flags of a training command that give `cfg`: one per setting that differs from its Config's default.

    A preset given (--recipe report) comes with every setting it sets, even one at its Config's
    default: left out, that one would take the preset's value instead.
    """
    defaults, values = asdict(type(cfg)()), asdict(cfg)
    given = {name for name, value in values.items() if value != defaults[name]}
    for f in fields(cfg):
        if f.name in given:
            given |= set(f.metadata.get("presets", {}).get(values[f.name], {}))
    flags = []
    for name, value in values.items():
        if name not in given:
            continue
        flag = name.replace("_", "-")
        # --name=value: a value that starts with "-" would read as another flag.
        flags.append((f"--{flag}" if value else f"--no-{flag}") if isinstance(value, bool) else f"--{flag}={value}")
    return flags


def training_command(job: Job) -> list[str]:
    """The task's training command for `job`: resuming the run in its folder, or replacing what is there."""
    same = cache.progress(job.cfg)[0]
    cfg = replace(job.cfg, resume=same, overwrite=not same)
    return [sys.executable, "-m", load_task(job.task).training, *command_flags(cfg)]


def last_line(path: Path) -> str:
    """The last non-empty line of a log: the error, for a run that failed."""
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1].strip()[:200] if lines else "no output"


def log_header(job: Job, done: int) -> bytes:
    """The line that begins a call's output in a run's log."""
    resuming = f", resuming after iteration {done}" if done else ""
    return f"--- {datetime.now().astimezone().isoformat(timespec='seconds')} {job.title}{resuming}\n".encode()


def train_locally(jobs: list[Job], progress: Progress, parallel: int, threads: int) -> list[Failure]:
    """Train the jobs on this machine, `parallel` training commands at once with `threads` threads each; a `Runner`.

    Returns:
        The jobs that failed; the others are trained. An interrupted call ends the commands still
        running, whose runs resume next time.
    """
    env = {
        **os.environ,
        "OMP_NUM_THREADS": str(threads),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    stopping = threading.Event()
    running: set[subprocess.Popen] = set()
    lock = threading.Lock()

    def train(job: Job) -> Failure | None:
        done = cache.progress(job.cfg)[1]
        job.folder.mkdir(parents=True, exist_ok=True)
        with job.log.open("ab") as log, lock:
            if stopping.is_set():
                return None
            log.write(log_header(job, done))
            log.flush()
            process = subprocess.Popen(training_command(job), stdout=log, stderr=subprocess.STDOUT, env=env)
            running.add(process)
        progress.start(job, done)
        start = time.monotonic()
        _follow(process, job, progress)
        with lock:
            running.discard(process)
        if process.returncode == 0:
            cache.write_timing(job.cfg, time.monotonic() - start, done)
            progress.end(job)
            return None
        how = f"signal {-process.returncode}" if process.returncode < 0 else f"exit code {process.returncode}"
        failure = Failure(job, f"{how}: {last_line(job.log)}")
        progress.end(job, failure.reason)
        return failure

    with ThreadPoolExecutor(parallel, thread_name_prefix="bench.jobs") as pool:
        futures = []
        try:
            futures += [pool.submit(train, job) for job in jobs]
            return [failure for future in futures if (failure := future.result())]
        finally:  # on an error or an interruption: the commands still running stop, resumable
            with lock:
                stopping.set()
                for process in running:
                    process.terminate()


def _follow(process: subprocess.Popen, job: Job, progress: Progress) -> None:
    """Wait for a job's training command to end, reporting its iterations as they complete."""
    while True:
        try:
            process.wait(POLL_SECONDS)
            break
        except subprocess.TimeoutExpired:
            progress.advance(job, cache.progress(job.cfg)[1])
    progress.advance(job, cache.progress(job.cfg)[1])


def changed_settings(base: DaggerConfig, flags: str, option: str, prog: str, seeds_flag: str) -> dict[str, Any]:
    """The settings that training flags change in `base`, read as if typed after its own command line.

    E.g. {"lr": 1e-3} for "--lr 1e-3".

    Args:
        base: the run the flags go on top of.
        flags: the flags, as one string.
        option: the benchmark's option that gave them, named in errors.
        prog: the benchmark's name.
        seeds_flag: the benchmark's option that sets the training seeds, named in errors.

    Raises:
        ValueError: they set the seed, which a benchmark sets itself. Bad flags end the program with
            one line, as the training script would.
    """
    argv = command_flags(base) + shlex.split(flags)
    changed = parse_config(type(base), option, argv, prog=f"{prog} {option}")
    changes = {k: v for k, v in asdict(changed).items() if v != getattr(base, k)}
    if "seed" in changes:
        raise ValueError(f"{option} is for training settings; {seeds_flag} sets the seeds")
    return changes


def train_seeds(
    task: str, settings: dict[str, DaggerConfig], seeds: int, work_dir: Path, runner: Runner
) -> dict[str, list[cache.Run]]:
    """Training seeds 0..seeds-1 of each setting, from the cache, trained there first where it lacks them.

    The runs train seed by seed, so that the settings of one seed train side by side under the same load.

    Args:
        task: the task's name.
        settings: label -> training config; its seed is replaced by each training seed.
        seeds: how many training seeds.
        work_dir: the cache (bench.cache.place).
        runner: what trains them (train_locally, or bench.ray_runs.run_on_ray).

    Returns:
        label -> the complete runs, by seed.

    Raises:
        TrainingError: some runs failed; the others were trained.
    """
    configs = {
        label: [cache.place(task, replace(cfg, seed=s), work_dir) for s in range(seeds)]
        for label, cfg in settings.items()
    }
    train_all([Job(task, label, configs[label][s]) for s in range(seeds) for label in configs], runner)
    return {label: [cache.load(c) for c in cs] for label, cs in configs.items()}
