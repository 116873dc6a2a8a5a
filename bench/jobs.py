"""The benchmark's runs and evaluations side by side: the local worker processes, and what bench/ray_runs.py shares.

bench.run plans every run a call needs, hands those that the cache does not hold complete to a
runner (`train_all`), then evaluates them all from the cache. A runner trains each `Job` in its
cache folder (bench/cache.py), tells a `Board` how far each one is, and returns the jobs that
failed, having trained the others.

`Workers` are the processes on this machine (`python -m bench.jobs`, --jobs of them): each trains
one run after another, and then plays the call's evaluations (bench/evaluation.py), so that each
imports torch and the tasks once. Each sets --threads-per-run torch threads (torch.set_num_threads,
and OMP_NUM_THREADS in its environment) before any torch work: torch's float sums depend on the
thread count, so a run's weights depend on it and not on how many runs train beside it.
Processes, not threads, because of the GIL and torch's process-wide state. What a run prints,
Python's output and C's, goes to WORK_DIR/TASK/NAME/train.log. Its progress is read from its
manifest, which it rewrites atomically after every iteration, so an interrupted call leaves every
run resumable; a worker that dies fails its run only, and a fresh one takes the next. One that
dies in an evaluation ends the call (`WorkerDied`): an evaluation is rerun with the next call.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import shlex
import shutil
import struct
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, TextIO

import torch

from bench import cache
from bench.evaluation import Evaluation, Played, play
from bench.tasks import TASKS
from common.cli import parse_config
from common.dagger import DaggerConfig
from common.native_output import quiet_native_output

ROOT = Path(__file__).resolve().parents[1]  # the repository root, which a run's process imports the project from
POLL_SECONDS = 0.5


@dataclass(frozen=True, eq=False)  # each job is itself: a key of the runners' tables
class Job:
    """One training run of the benchmark.

    Attributes:
        task: the task's name, a key of bench.tasks.TASKS.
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


def _eta(elapsed: float, done: int, left: int) -> str:
    """The time `left` more steps take at the pace of the `done` steps so far."""
    return _clock(elapsed / done * left) if done else "?"


@dataclass
class _Live:
    """What the board knows of a running job."""

    start: float
    first: int  # iterations complete when it started
    done: int


class Board:
    """Live progress of the runs a call trains: one line per active run (iteration k/N, elapsed time, ETA) and a total.

    On a terminal the lines are redrawn in place; elsewhere a line is printed when a run starts,
    completes an iteration or ends.

    Args:
        jobs: the runs to train.
        stream: where the lines go.
    """

    def __init__(self, jobs: list[Job], stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.runs = len(jobs)
        self.left = sum(j.cfg.iterations - cache.progress(j.cfg)[1] for j in jobs)  # iterations still to train
        self.ended = self.failed = self.iterations = 0
        self.start_time = time.monotonic()
        self._live: dict[Job, _Live] = {}
        self._drawn = 0  # lines of the live block on the terminal
        self._closed = False

    def start(self, job: Job, done: int) -> None:
        """`job` starts, with `done` iterations already complete."""
        self._live[job] = _Live(time.monotonic(), done, done)
        resuming = f", resuming after iteration {done}" if done else ""
        self._event(f"{job.title}: training {job.folder.name}{resuming}", permanent=False)

    def advance(self, job: Job, done: int) -> None:
        """`job` has completed `done` iterations."""
        live = self._live[job]
        if done > live.done:
            self.iterations += done - live.done
            self.left -= done - live.done
            live.done = done
            self._event(self._line(job), permanent=False)

    def end(self, job: Job, reason: str | None = None) -> None:
        """`job` completed, or failed for `reason`."""
        live = self._live.pop(job)
        self.left -= job.cfg.iterations - live.done  # a failed run's iterations are left undone
        self.ended += 1
        if reason is None:
            self._event(f"{job.title}: done in {_clock(time.monotonic() - live.start)}; {self._total()}")
        else:
            self.failed += 1
            self._event(f"{job.title}: FAILED ({reason}); its log: {job.log}")

    def redraw(self) -> None:
        """Refresh the elapsed times and ETAs on a terminal."""
        if self.tty:
            self._event("")

    def close(self) -> None:
        """Replace the live block by the total."""
        self._closed = True
        self._event(self._total())

    def _line(self, job: Job) -> str:
        live = self._live[job]
        elapsed = time.monotonic() - live.start
        eta = _eta(elapsed, live.done - live.first, job.cfg.iterations - live.done)
        return f"{job.title}: iteration {live.done}/{job.cfg.iterations}, {_clock(elapsed)} elapsed, ETA {eta}"

    def _total(self) -> str:
        elapsed = time.monotonic() - self.start_time
        return (
            f"{self.ended - self.failed}/{self.runs} runs done, {len(self._live)} running, {self.failed} failed; "
            f"{_clock(elapsed)} elapsed, ETA {_eta(elapsed, self.iterations, self.left)}"
        )

    def _event(self, line: str, permanent: bool = True) -> None:
        """Off a terminal, print `line` (if any). On one, redraw the live block, with `line` above it if permanent."""
        if not self.tty:
            if line:
                print(line, file=self.stream, flush=True)
            return
        width = shutil.get_terminal_size().columns - 1  # a wrapped line in the block would break the cursor arithmetic
        block = [] if self._closed else [self._line(job)[:width] for job in self._live] + [self._total()[:width]]
        erase = f"\x1b[{self._drawn}F\x1b[J" if self._drawn else ""
        kept = line + "\n" if permanent and line else ""
        self.stream.write(erase + kept + "".join(b + "\n" for b in block))
        self.stream.flush()
        self._drawn = len(block)


Runner = Callable[[list[Job], Board], list[Failure]]
"""Trains the jobs, reporting to the board; returns those that failed."""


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
    board = Board(list(todo.values()), sys.stdout)
    failures = runner(list(todo.values()), board)
    board.close()
    if failures:
        named = "; ".join(f"{f.job.title} ({f.reason}, log {f.job.log})" for f in failures)
        raise TrainingError(f"{len(failures)} of {len(todo)} training runs failed: {named}")


def changed_settings(config: type[DaggerConfig], flags: str, option: str, prog: str) -> dict[str, Any]:
    """The settings that training flags change from `config`'s defaults, e.g. {"lr": 1e-3} for "--lr 1e-3".

    Args:
        config: the task's training config.
        flags: the flags, as one string.
        option: the benchmark's option that gave them, named in errors.
        prog: the benchmark's name.

    Raises:
        ValueError: they set the seed, which a benchmark sets itself. Bad flags end the program with
            one line, as the training script would.
    """
    changed = parse_config(config, option, shlex.split(flags), prog=f"{prog} {option}")
    defaults = asdict(config())
    changes = {k: v for k, v in asdict(changed).items() if v != defaults[k]}
    if "seed" in changes:
        raise ValueError(f"{option} is for training settings; --seeds sets the seeds")
    return changes


def train_seeds(
    task: str, settings: dict[str, DaggerConfig], seeds: int, work_dir: Path, workers: Workers
) -> dict[str, list[cache.Run]]:
    """Training seeds 0..seeds-1 of each setting, from the cache, trained there first where it lacks them.

    The runs train seed by seed, so that the settings of one seed train side by side under the
    same load, in the worker processes, which may then play the evaluations.

    Args:
        task: the task's name.
        settings: label -> training config; its seed is replaced by each training seed.
        seeds: how many training seeds.
        work_dir: the cache (bench.cache.place).
        workers: the processes that train them.

    Returns:
        label -> the complete runs, by seed.

    Raises:
        TrainingError: some runs failed; the others were trained.
    """
    configs = {
        label: [cache.place(task, replace(cfg, seed=s), work_dir) for s in range(seeds)]
        for label, cfg in settings.items()
    }
    jobs = [Job(task, label, configs[label][s]) for s in range(seeds) for label in configs]
    train_all(jobs, workers.train)
    return {label: [cache.load(c) for c in cs] for label, cs in configs.items()}


def _last_line(text: str) -> str:
    """The last non-empty line of a log: the error, for a run that failed."""
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1].strip()[:200] if lines else "no output"


@contextlib.contextmanager
def output_to(path: Path) -> Iterator[None]:
    """Send this process's stdout and stderr, Python's and C's alike (PyBullet prints from C), to the end of `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with path.open("ab") as log:
            log.write(f"--- {datetime.now().astimezone().isoformat(timespec='seconds')}\n".encode())
            log.flush()
            os.dup2(log.fileno(), 1)
            os.dup2(log.fileno(), 2)
            yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)


def one_line(error: BaseException) -> str:
    """An error's type and the first line of its message."""
    return f"{type(error).__name__}: {str(error).strip()}".splitlines()[0][:200]


def train_here(task: str, cfg: DaggerConfig, stop_after: int | None = None) -> str | None:
    """Train one run (up to iteration `stop_after`, default the last) in this process, its output going to its log.

    Returns:
        None, or why it failed, on one line (the traceback is in the log).
    """
    with output_to(cache.folder(cfg) / cache.LOG_FILE):
        try:
            cache.train(TASKS[task].task, cfg, stop_after)
        except Exception as e:  # any error of one run is reported, and the others go on
            traceback.print_exc()
            return one_line(e)
    return None


class WorkerDied(ChildProcessError):  # an OSError, so that the scripts end on it with one line
    """A worker process ended before answering."""


_LENGTH = struct.Struct("<Q")  # the byte count that precedes each message between this process and a worker


def _send(stream: BinaryIO, message: Any) -> None:
    """Write one message: its pickle's length, then the pickle."""
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def _receive(stream: BinaryIO) -> tuple[bool, Any]:
    """Read one message: (True, it), or (False, None) where the stream ends before a whole one."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        return False, None
    (length,) = _LENGTH.unpack(head)
    data = stream.read(length)
    return (True, pickle.loads(data)) if len(data) == length else (False, None)


class _Worker:
    """A process on this machine that trains runs and plays evaluations one after another, importing torch once.

    It reads requests on its stdin and answers on a pipe of its own, one at a time. Outside a run
    its output (PyBullet's banner on import, or why it could not start) goes to a pipe read only if
    it dies, so that it does not break the progress lines.
    """

    def __init__(self, threads: int) -> None:
        answers, write_end = os.pipe()
        env = {
            **os.environ,
            "OMP_NUM_THREADS": str(threads),
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        }
        self.process = subprocess.Popen(
            [sys.executable, "-m", "bench.jobs", str(threads), str(write_end)],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=env,
            pass_fds=(write_end,),
        )
        os.close(write_end)
        self.answers = os.fdopen(answers, "rb")
        self.job: Job | None = None  # the run it trains
        self.since = 0.0  # when it took the job
        self.resumed_after = 0  # the job's iterations complete before

    def ask(self, *request: Any) -> None:
        """Send a request: ("train", task, cfg) or ("play", evaluation)."""
        with contextlib.suppress(BrokenPipeError):  # it died: `answer` says why
            _send(self.process.stdin, request)

    def give(self, job: Job, done: int) -> None:
        """Start training `job`, of which `done` iterations are complete."""
        self.job, self.since, self.resumed_after = job, time.monotonic(), done
        self.ask("train", job.task, job.cfg)

    def answer(self) -> Any:
        """Its answer to the request, once `answers` is readable.

        Raises:
            WorkerDied: it ended without a whole one; the message says why, on one line.
        """
        whole, answer = _receive(self.answers)
        if whole:
            return answer
        code = self.process.wait()
        how = f"signal {-code}" if code < 0 else f"exit code {code}"
        detail = self.process.stderr.read().decode(errors="replace")  # what it printed outside a run
        if "Traceback" not in detail and self.job and self.job.log.exists():  # it died in the run, not on an import
            detail = self.job.log.read_text(errors="replace")
        raise WorkerDied(f"its process died ({how}): {_last_line(detail)}")  # "its": the run's, or the evaluation's

    def stop(self) -> None:
        """End the process, whatever it is doing."""
        self.process.terminate()
        self.process.wait()
        for stream in (self.process.stdin, self.process.stderr, self.answers):
            with contextlib.suppress(BrokenPipeError):  # closing flushes, to a process that may be gone
                stream.close()


class Workers:
    """Up to `parallel` worker processes on this machine, each with `threads` torch threads, started when first needed.

    Where the same `Workers` trains the runs and then plays the evaluations, the processes that
    trained play them, already warm (with the memory a run left them: common/dagger.py hands the
    freed heap back after every iteration). Use it as a context manager: leaving the block ends
    them, whatever they are doing.

    Args:
        parallel: processes at most, at least 1.
        threads: torch threads of each (and its OMP_NUM_THREADS).
    """

    def __init__(self, parallel: int, threads: int) -> None:
        if parallel < 1 or threads < 1:
            raise ValueError(f"Workers needs at least one process and one thread, got {parallel} and {threads}")
        self.parallel, self.threads = parallel, threads
        self._workers: list[_Worker] = []

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self._drop(list(self._workers))

    def _start(self, wanted: int) -> list[_Worker]:
        """The processes, started up to `wanted` of them (within `parallel`)."""
        while len(self._workers) < min(self.parallel, wanted):
            self._workers.append(_Worker(self.threads))
        return self._workers

    def _drop(self, gone: Iterable[_Worker]) -> None:
        """End these processes, whose answers will not be read; fresh ones start when needed."""
        gone = list(gone)
        for worker in gone:
            worker.stop()
        self._workers[:] = [w for w in self._workers if w not in gone]

    def train(self, jobs: list[Job], board: Board) -> list[Failure]:
        """Train the jobs; a `Runner`.

        Args:
            jobs: the runs, started in this order.
            board: told of every start, iteration and end.

        Returns:
            The jobs that failed: a process that dies fails its job only, and a fresh one takes the
            next. An interrupted call stops the others, which resume next time.
        """
        waiting, failures = list(jobs), []
        workers = self._start(len(jobs))
        try:
            while waiting or any(w.job for w in workers):
                for worker in workers:
                    if worker.job is None and waiting:
                        job = waiting.pop(0)
                        done = cache.progress(job.cfg)[1]
                        board.start(job, done)
                        worker.give(job, done)
                busy = [w for w in workers if w.job]
                ready, _, _ = select.select([w.answers for w in busy], [], [], POLL_SECONDS)
                for worker in busy:
                    board.advance(worker.job, cache.progress(worker.job.cfg)[1])
                    if worker.answers in ready:
                        job = worker.job
                        try:
                            reason = worker.answer()
                        except WorkerDied as died:
                            reason = str(died)
                        if reason:
                            failures.append(Failure(job, reason))
                        else:
                            cache.write_timing(job.cfg, time.monotonic() - worker.since, worker.resumed_after)
                        board.end(job, reason)
                        worker.job = None
                        if worker.process.poll() is not None:  # it died: a fresh one takes the next job
                            worker.stop()
                            workers[workers.index(worker)] = _Worker(self.threads)
                board.redraw()
        finally:
            self._drop([w for w in workers if w.job])
        return failures

    def play(self, evaluations: list[Evaluation]) -> Iterator[Played]:
        """Play the evaluations in the processes, each on the next free one.

        A thread hands them out, so that the processes go on playing while the caller works on what
        was yielded (bench.run measures one task while the next task's evaluations play).

        Args:
            evaluations: what to play.

        Yields:
            What each measured, in their order, as soon as it and those before it are done.

        Raises:
            What an evaluation raised, with the worker's traceback as a note, or WorkerDied. Either
            way, or when the iterator is closed early, the processes still playing are ended.
        """
        workers = self._start(len(evaluations))
        finished: dict[int, Played] = {}
        failure: list[BaseException] = []  # the first error; the hand-out stops on it
        news = threading.Condition()
        closing = threading.Event()

        def hand_out() -> None:
            waiting = list(enumerate(evaluations))
            busy: dict[_Worker, int] = {}  # worker -> the index of the evaluation it plays
            try:
                while (waiting or busy) and not closing.is_set():
                    for worker in workers:
                        if worker not in busy and waiting:
                            busy[worker], evaluation = waiting.pop(0)
                            worker.ask("play", evaluation)
                    ready, _, _ = select.select([w.answers for w in busy], [], [], POLL_SECONDS)
                    for worker in [w for w in busy if w.answers in ready]:
                        try:
                            played, error = worker.answer()
                        except WorkerDied as died:
                            driver = evaluations[busy[worker]].model or "the expert"
                            raise WorkerDied(f"evaluation of {driver}: {died}") from None
                        index = busy.pop(worker)
                        if error is not None:
                            raise error
                        with news:
                            finished[index] = played
                            news.notify()
            except BaseException as e:  # the caller raises it
                with news:
                    failure.append(e)
                    news.notify()
            finally:
                self._drop(busy)

        thread = threading.Thread(target=hand_out, name="bench.jobs.Workers.play", daemon=True)
        thread.start()
        try:
            for index in range(len(evaluations)):
                with news:
                    news.wait_for(lambda: index in finished or failure)  # noqa: B023 (called here, at once)
                    if failure:
                        raise failure[0]
                    played = finished.pop(index)
                yield played
        finally:
            closing.set()
            thread.join()


def _serve(threads: str, answers: str) -> None:
    """The loop of a `_Worker`'s process: answer each request read from stdin on the file descriptor `answers`.

    ("train", task, cfg) answers None, or why the run failed; ("play", evaluation) answers (what it
    measured, None), or (None, the error it raised).
    """
    torch.set_num_threads(int(threads))
    with os.fdopen(int(answers), "wb") as out:
        while True:
            whole, request = _receive(sys.stdin.buffer)
            if not whole:  # the caller closed the pipe
                return
            kind, *args = request
            if kind == "train":
                answer = train_here(*args)
            elif kind == "play":
                # PyBullet prints at every connect, into the pipe that is read only if this process dies.
                with quiet_native_output():
                    try:
                        answer = (play(*args), None)
                    except Exception as e:  # the caller raises it
                        e.add_note(traceback.format_exc())
                        answer = (None, e)
            else:
                raise ValueError(f"unknown request {kind!r}")
            if kind == "play" and answer[1] is not None:
                try:
                    pickle.loads(pickle.dumps(answer))
                except Exception:  # an error that does not survive the trip goes as its one line
                    answer = (None, RuntimeError(one_line(answer[1])))
            _send(out, answer)


if __name__ == "__main__":
    _serve(*sys.argv[1:])
