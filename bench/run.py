"""Reproduce the README's results: the expert, behaviour cloning and DAgger, with error bars and costs.

    python -m bench.run                          # both tasks, every default (hours on a 2-core CPU)
    python -m bench.run --quick --tasks path2d   # a smoke check of the whole pipeline
    python -m bench.run --ray auto               # the training runs on a Ray cluster (bench/ray_runs.py)
    python -m bench.run --tasks path2d --compare "--batch-size 64"   # CPU cost and success against the default
    python -m bench.run --tasks franka_pick --methods bc,dagger_gated --push 0.1   # pushed at test time too
    python -m bench.run --tasks franka_pick --methods bc,dagger_gated --training "--success placed"

Every training run is the task's own training command (python -m path2d.dagger_path2d, the
module its Task names) with only what a comparison varies changed: behaviour cloning
(BC) is beta = 1 in every iteration, with the same iterations and steps and so the same number
of expert labels; the report's DAgger mixes with blend or switch, the mixture always acting;
dagger_gated lets the expert take over (franka_pick's default); the sweep varies b of the default;
the cost comparison retrains it from scratch. Training seed s is --seed s, so seed 0 of the
task's default method is its default command.

A task is its package: --tasks NAME measures the task of NAME.task (common/task.py), by default
every folder of the repository that holds a task.py. A call first plans every run that its tasks
need, then trains those missing (bench/jobs.py: --jobs training commands at once, each with
--threads-per-run torch threads, its output in its own train.log; or Ray tasks with --ray), then
evaluates them. The weights depend on --threads-per-run, not on --jobs or --ray. Each run is
cached under --work-dir in a folder named by a hash of its settings (bench/cache.py). A run
whose run.json says it completed with those settings is reused; an unfinished one is resumed; so
a rerun, or one after a kill, trains only what is missing. A run that fails is reported with its
log and the others are trained; the call then stops with an error, before evaluating.
Evaluations are redone every time, each in an env of its own, --jobs at once
(bench/evaluation.py, bench/probes.py, bench/stats.py); the numbers depend on --threads-per-run,
not on --jobs. With --ray they are played on this machine.

--methods or --compare compare runs instead of the whole benchmark: each method's runs (with
--compare, also with those flags on top), on the test episodes and, with --push, with the arm
pushed at test time; a table of CPU seconds, successes and drift (the policy's error to the
expert on its own states and on the expert's) per training seed, and with --curves its success
against expert labels.

Test episodes use seeds 0..N-1, below the validation and collection seeds of training. Writes
OUT/results.json (every number, and per task the date, command line, machine and settings of
the call that evaluated it; a call updates only its own tasks; bench/report.py) and OUT/*.png.
Into docs/results, the default, it also rewrites the generated tables of README.md and
docs/RESULTS.md, between their `<!-- bench.run: ... -->` markers.
A cached run's training and wall times are those of the call that trained it.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import contextlib
import itertools
import shlex
from dataclasses import asdict
from datetime import datetime
from typing import Any

from bench.compare import compare_runs
from bench.evaluation import play_all
from bench.jobs import TrainingError, train_all
from bench.measure import TaskBench
from bench.report import generated_parts, machine, read_results, summary, update_results, write_generated
from bench.settings import DOCS_RESULTS, PROG, Config, plan, runner
from common.checkpoint import CheckpointError
from common.cli import guarded, parse_config
from common.dataset import DatasetError
from common.process import torch_threads
from common.task import ROOT, load_task


def benchmark(cfg: Config, command: str) -> dict[str, Any]:
    """Train the runs of every task of `cfg` that the cache lacks, then measure each task, updating OUT/results.json.

    Each task's entry records the date, command line, machine and settings of the call that
    evaluated it (a cached run's training times come from the call that trained it). Entries
    of tasks this call does not measure are kept (bench.report.update_results). The figures go
    beside results.json.

    Args:
        cfg: what to measure.
        command: the command line, recorded in results.json.

    Returns:
        The contents of results.json.
    """
    path = Path(cfg.out) / "results.json"
    results = read_results(path)  # a file that cannot be updated stops the call before any training
    tasks = {name: load_task(name) for name in cfg.task_names}
    plans = {name: plan(task, cfg) for name, task in tasks.items()}
    train_all([job for name, runs_plan in plans.items() for job in runs_plan.jobs(name)], runner(cfg))
    # Every task's evaluations play in one pool; each task is measured and written as soon as its own are done.
    benches = {name: TaskBench(tasks[name], cfg, runs_plan) for name, runs_plan in plans.items()}
    wanted = {name: bench.evaluations() for name, bench in benches.items()}
    played = play_all([e for es in wanted.values() for e in es], cfg.evaluation_processes, cfg.threads_per_run)
    with contextlib.closing(played):  # an error ends the processes still playing
        for name, bench in benches.items():
            task_played = list(itertools.islice(played, len(wanted[name])))
            with torch_threads(cfg.threads_per_run):  # as in the evaluation processes, whatever --jobs is
                measured = bench.measure(task_played, path.parent)
            entry = {
                "date": datetime.now().astimezone().isoformat(timespec="seconds"),
                "command": command,
                "machine": machine(),
                "config": asdict(cfg),
                **measured,
            }
            results = update_results(path, name, entry)
    if path.parent.resolve() == DOCS_RESULTS:  # the committed results: their tables in the docs follow
        for doc in (ROOT / "README.md", ROOT / "docs" / "RESULTS.md"):
            write_generated(doc, generated_parts(results))
    return results


def main(argv: list[str] | None = None) -> None:
    """Parse the command line (sys.argv when None), measure, print the summary."""
    argv = sys.argv[1:] if argv is None else argv
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    if cfg.comparing:
        compare_runs(cfg)
        return
    results = benchmark(cfg, " ".join([PROG, shlex.join(argv)]).strip())
    print(summary({"tasks": {name: results["tasks"][name] for name in cfg.task_names}}))
    print(f"\nwrote {Path(cfg.out) / 'results.json'}")


if __name__ == "__main__":
    guarded(main, (FileExistsError, DatasetError, CheckpointError, ValueError, OSError, TrainingError), PROG)
