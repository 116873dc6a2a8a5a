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

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import contextlib
import functools
import hashlib
import itertools
import json
import os
import shlex
import statistics
import tempfile
from dataclasses import asdict, dataclass, replace
from datetime import datetime
from typing import Any, NamedTuple

import numpy as np
import torch

from bench import figures
from bench.cache import NOT_SETTINGS, Run, load, place, settings_key
from bench.env_speed import OURS, STOCK, compare
from bench.evaluation import Evaluation, Played, play_all
from bench.jobs import Job, Runner, TrainingError, changed_settings, train_all, train_locally, train_seeds, usable_cores
from bench.probes import describe
from bench.report import generated_parts, machine, read_results, summary, update_results, write_generated
from bench.stats import across_seeds, pool_curves, versus, wilson_interval
from common.checkpoint import CheckpointError, load_policy
from common.cli import arg, check_minimum, check_names, guarded, parse_config
from common.dagger import DaggerConfig, check_test_episodes
from common.dataset import AggregatedDataset, DatasetError
from common.fileio import atomic_write_bytes, check_folder_writable, check_writable, output_of
from common.process import torch_threads
from common.rollout import resolve_device
from common.task import ROOT, Task, load_task, task_names
from common.train import mse

PROG = "python -m bench.run"
MSE_KEYS = ("mse_own_states", "mse_expert_states")
DOCS_RESULTS = ROOT / "docs" / "results"  # the default --out, whose tables README.md and docs/RESULTS.md show
LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray binds 127.0.0.1, as it does on a laptop
METHODS = {  # name -> what it changes in the task's default training config
    "bc": {"beta_schedule": "constant", "beta_base": 1.0, "gate_threshold": 0.0},
    # The report's DAgger: the mixture always acts, whatever gate the task's default has.
    "dagger_blend": {"mixing": "blend", "gate_threshold": 0.0},
    "dagger_switch": {"mixing": "switch", "gate_threshold": 0.0},
    # The gated expert (common/collection.py): the expert takes over for 5 steps whenever the action
    # about to be executed (the mixture's) is off by more than half an action bound in some component.
    "dagger_gated": {"gate_threshold": 0.5},
}
# What the methods, the beta sweep and the cost comparison set: --training leaves them alone.
VARIED = {k for changes in METHODS.values() for k in changes} | {"beta_schedule", "beta_base", "retrain_epochs"}
CURVE_METHODS = ("bc", "dagger_blend", "dagger_gated")
# Training settings of --quick: enough to run every step of the pipeline, not to learn anything.
QUICK_TRAINING = {
    "iterations": 2,
    "steps_per_iter": 30,
    "train_steps": 10,
    "batch_size": 16,
    "val_episodes": 2,
    "image_size": 32,
}
QUICK_BENCH = {
    "test_episodes": 6,
    "train_seeds": 2,
    "sweep_seeds": 1,
    "sweep_bases": "0,0.9",
    "curve_every": 1,
    "curve_episodes": 3,
    "retrain_epochs": 2,
    "speed_steps": 20,
    "speed_rounds": 1,
}


@dataclass
class Config:
    """Reproduce the README's results."""

    tasks: str = arg(",".join(task_names()), "comma-separated tasks to measure, each a package NAME with NAME.task")
    out: str = arg("", "folder of results.json and the figures (empty: docs/results, or WORK_DIR/quick with --quick)")
    work_dir: str = arg("data/bench", "cache of training runs, one folder per run")
    test_episodes: int = arg(200, "held-out test episodes per policy, seeds 0..N-1")
    train_seeds: int = arg(3, "training seeds 0..S-1 per method")
    sweep_seeds: int = arg(1, "training seeds per b of the beta sweep")
    sweep_bases: str = arg("0,0.3,0.5,0.7,0.9", "the b of the beta sweep, comma-separated, each in [0, 1]")
    curve_every: int = arg(3, "score every k-th iteration's model (and the last) for the curves")
    curve_episodes: int = arg(50, "test episodes per model on the curves, seeds 0..N-1")
    retrain_epochs: int = arg(20, "epochs per iteration of the retrain-from-scratch run of the cost comparison")
    speed_steps: int = arg(300, "timed steps per env and round of the Franka speed comparison")
    speed_rounds: int = arg(3, "rounds of the Franka speed comparison; the median is kept")
    device: str = arg("auto", "torch device: auto (cuda when present), cpu, cuda")
    jobs: int = arg(
        0,
        "training runs, then evaluations, at once on this machine, each a process of --threads-per-run threads. "
        f"0: the usable cores (here {usable_cores()}) divided by --threads-per-run. Keep --jobs x --threads-per-run "
        "within the cores (more only slows each run down) and --jobs x a run's memory within the machine's",
    )
    threads_per_run: int = arg(
        1,
        "torch threads of each training run (and its OMP_NUM_THREADS) and of each evaluation process: the weights "
        "and numbers depend on this, not on --jobs",
    )
    ray: str = arg(
        "",
        "train the runs as Ray tasks instead (pip install -e '.[ray]'): the cluster's address "
        "HOST:PORT, auto (the cluster this machine belongs to) or local (a new Ray instance on this machine)",
    )
    training: str = arg("", "training flags on top of every run's, e.g. \"--success placed\" (the test env's too)")
    methods: str = arg("", f"instead of the benchmark: compare these methods, of {', '.join(METHODS)}")
    compare: str = arg(
        "",
        "instead of the benchmark: compare each method of --methods (by default the task's default) with and without "
        'these training flags on top, e.g. "--batch-size 32"',
    )
    push: float = arg(0.0, "--methods and --compare: also test with the arm pushed this far, metres (franka_pick)")
    curves: str = arg("", "--methods and --compare: also draw success against expert labels into this PNG")
    json: str = arg("", "--methods and --compare: also write every number to this JSON file")
    quick: bool = arg(
        False,
        f"smoke check: runs of {QUICK_TRAINING['iterations']} iterations of {QUICK_TRAINING['steps_per_iter']} steps "
        f"on {QUICK_TRAINING['image_size']}-pixel images, few episodes; sets "
        + ", ".join("--" + k.replace("_", "-") for k in QUICK_BENCH)
        + " where the command line leaves them at their defaults",
    )

    def __post_init__(self) -> None:
        if self.quick:  # what the command line sets itself stays
            for name, value in QUICK_BENCH.items():
                if getattr(self, name) == self.__dataclass_fields__[name].default:
                    setattr(self, name, value)
        # A smoke check's numbers mean nothing: by default they stay out of docs/.
        self.out = self.out or (str(Path(self.work_dir) / "quick") if self.quick else "docs/results")
        check_names("--tasks", self.tasks, check=load_task)
        check_names("--methods", self.methods, choices=METHODS, allow_empty=True)
        resolve_device(self.device)  # a device this machine lacks stops the call before any training
        check_minimum(
            self,
            1,
            "test_episodes",
            "train_seeds",
            "sweep_seeds",
            "curve_every",
            "curve_episodes",
            "retrain_epochs",
            "speed_steps",
            "speed_rounds",
            "threads_per_run",
        )
        check_minimum(self, 0, "jobs")
        if self.ray and self.jobs:
            raise ValueError(
                "--jobs is for this machine; on Ray, the cluster's CPUs set how many runs train at once, and "
                "this machine's cores over --threads-per-run how many evaluations play at once"
            )
        if not self.ray:
            self.jobs = self.jobs or self.evaluation_processes
        check_test_episodes(self.test_episodes, self.curve_episodes)
        try:
            bases = self.sweep_base_values
        except ValueError:
            bases = []
        if not bases or not all(0 <= b <= 1 for b in bases):
            raise ValueError(f"--sweep-bases must be numbers in [0, 1], comma-separated, got {self.sweep_bases!r}")
        if not self.comparing and (self.push or self.curves or self.json):
            raise ValueError("--push, --curves and --json are for a comparison: give --methods or --compare")
        if self.training and not self.comparing and Path(self.out).resolve() == DOCS_RESULTS:
            raise ValueError("--training runs are not the committed results: give --out, or compare with --methods")
        for flag, path in (("--json", self.json), ("--curves", self.curves)):
            if path:
                check_writable(path, flag)
        check_folder_writable(self.work_dir, "--work-dir")
        if not self.comparing:
            check_folder_writable(self.out, "--out")

    @property
    def comparing(self) -> bool:
        """Whether the call compares some runs (--methods, --compare) rather than running the whole benchmark."""
        return bool(self.methods or self.compare)

    @property
    def sweep_base_values(self) -> list[float]:
        """The b of the beta sweep, in order, each once."""
        return list(dict.fromkeys(float(b) for b in self.sweep_bases.split(",") if b.strip()))

    @property
    def method_names(self) -> list[str]:
        """The methods that --methods names, in order."""
        return self.methods.split(",") if self.methods else []

    @property
    def evaluation_processes(self) -> int:
        """How many evaluations play at once on this machine: --jobs, or with --ray its cores over --threads-per-run."""
        return self.jobs or max(1, usable_cores() // self.threads_per_run)

    @property
    def task_names(self) -> list[str]:
        """The tasks asked for, in order."""
        return self.tasks.split(",")


def default_method(base: DaggerConfig) -> str:
    """The method that trains `base` itself: the task's default DAgger (its cost and visits are the default run's)."""
    for method, changes in METHODS.items():
        if settings_key(replace(base, **changes)) == settings_key(base):
            return method
    raise ValueError(f"the default training config is none of the methods {', '.join(METHODS)}")


def base_config(task: Task, cfg: Config) -> DaggerConfig:
    """The task's default training config (shrunk with --quick, --training on top) that every run of the call varies."""
    # A run is one process on its cores, as --jobs counts them: its validation plays in it.
    base = replace(task.config()(), device=cfg.device, num_envs=0, **(QUICK_TRAINING if cfg.quick else {}))
    changes = changed_settings(base, cfg.training, "--training", PROG, "--train-seeds")
    varied = sorted(set(changes) & VARIED)
    if varied:
        raise ValueError(f"--training sets {', '.join(varied)}, which the benchmark varies itself")
    return replace(base, **changes)


class RunPlan(NamedTuple):
    """The training runs that one task's measurements need, placed in the cache (bench.cache.place).

    Attributes:
        methods: per method of METHODS, one run per training seed.
        sweep: per b of --sweep-bases, one run per sweep seed.
        retrain: the default run, retrained from scratch every iteration.
    """

    methods: dict[str, list[DaggerConfig]]
    sweep: dict[float, list[DaggerConfig]]
    retrain: DaggerConfig

    def jobs(self, task: str) -> list[Job]:
        """Every run of the plan, named for the progress lines."""
        return (
            [Job(task, method, c) for method, configs in self.methods.items() for c in configs]
            + [Job(task, f"sweep b={b:g}", c) for b, configs in self.sweep.items() for c in configs]
            + [Job(task, "retrain", self.retrain)]
        )


def plan(task: Task, cfg: Config) -> RunPlan:
    """The runs that measuring `task` needs: its default config with what each comparison varies."""
    base = base_config(task, cfg)

    def run(seed: int, **changes: Any) -> DaggerConfig:
        return place(task.name, replace(base, seed=seed, **changes), Path(cfg.work_dir))

    return RunPlan(
        methods={method: [run(s, **changes) for s in range(cfg.train_seeds)] for method, changes in METHODS.items()},
        sweep={
            b: [run(s, beta_schedule="exponential", beta_base=b) for s in range(cfg.sweep_seeds)]
            for b in cfg.sweep_base_values
        },
        retrain=run(0, retrain_epochs=cfg.retrain_epochs),
    )


def runner(cfg: Config) -> Runner:
    """What trains the runs: the training commands on this machine, or Ray tasks with --ray."""
    if not cfg.ray:
        return functools.partial(train_locally, parallel=cfg.jobs, threads=cfg.threads_per_run)
    try:
        if cfg.ray == "local":
            # Ray reads this on import: a cluster of this machine alone listens on the loopback address only.
            os.environ.setdefault(LOCAL_ONLY, "0")
        from bench import ray_runs  # Ray is an optional dependency (requirements-ray.txt)
    except ModuleNotFoundError as e:
        raise ValueError(f"--ray needs {e.name}: pip install -e '.[ray]'") from None
    return functools.partial(ray_runs.run_on_ray, address=cfg.ray, threads=cfg.threads_per_run)


class TaskBench:
    """Measures the trained runs of one task.

    Its `evaluations` are played by the caller, together with the other tasks' (bench/evaluation.py),
    and handed to `measure`.

    Args:
        task: the task.
        cfg: the call's settings.
        runs_plan: the task's runs, all trained.
    """

    def __init__(self, task: Task, cfg: Config, runs_plan: RunPlan) -> None:
        self.task, self.cfg = task, cfg
        self.base = base_config(task, cfg)
        self.kwargs = self.base.task_kwargs()
        self.device = resolve_device(cfg.device)
        self.default = default_method(self.base)
        self.runs = {method: [load(c) for c in configs] for method, configs in runs_plan.methods.items()}
        self.sweep_runs = {b: [load(c) for c in configs] for b, configs in runs_plan.sweep.items()}
        self.retrain = load(runs_plan.retrain)
        # The sweep's b of the task's default is its default method's seed 0: each run is tested once, by folder.
        every = [*(r for rs in self.runs.values() for r in rs), *(r for rs in self.sweep_runs.values() for r in rs)]
        self.tested = {r.models_dir: r for r in every}
        self.on_curves = [
            (r, i) for m in CURVE_METHODS for r in self.runs[m] for i in curve_iterations(r, self.cfg.curve_every)
        ]

    def evaluations(self) -> list[Evaluation]:
        """Every evaluation that `measure` needs, in the order it takes them: the --test-episodes tests first."""
        cfg = self.cfg
        return [
            self.evaluation(None, cfg.test_episodes),
            *(self.evaluation(folder / "best.pth", cfg.test_episodes) for folder in self.tested),
            self.evaluation(None, cfg.curve_episodes, keep_states=True),
            *(self.evaluation(r.models_dir / f"model_{i}.pth", cfg.curve_episodes) for r, i in self.on_curves),
        ]

    def evaluation(self, model: Path | None, episodes: int, keep_states: bool = False) -> Evaluation:
        """A checkpoint (the expert when None) on seeds 0..episodes-1."""
        return Evaluation(
            self.task.name,
            self.kwargs.env,
            self.kwargs.expert,
            str(model or ""),
            tuple(range(episodes)),
            keep_states,
            str(self.device),
        )

    def measure(self, played: list[Played], out: Path) -> dict[str, Any]:
        """Every measurement of this task; writes its figures to `out`.

        Args:
            played: what each of `evaluations` measured, in its order.
            out: the folder of the figures.

        Returns:
            The task's part of results.json.
        """
        name, cfg, runs = self.task.name, self.cfg, self.runs
        if len(played) != len(self.evaluations()):
            raise ValueError(f"{name}: {len(played)} evaluations played, {len(self.evaluations())} needed")
        results = iter(played)
        expert = next(results)
        tests = {folder: next(results) for folder in self.tested}
        with tempfile.TemporaryDirectory(prefix="expert-states-") as folder:  # a dataset holds its samples in memory
            states = expert_states(self.task.name, next(results), Path(folder))
        curve_rows = {
            (r.models_dir, i): curve_row(self.task, r, i, next(results), states, self.device) for r, i in self.on_curves
        }

        def test_stats(run: Run) -> dict[str, Any]:
            return {
                "seed": run.cfg.seed,
                **describe(tests[run.models_dir].episodes),
                "run": run.name,
                "wall_seconds": run.wall_seconds,
                "resumed_after_iteration": run.resumed_after,
            }

        methods = {"expert": describe(expert.episodes)} | {
            m: across_seeds([test_stats(r) for r in rs]) for m, rs in runs.items()
        }
        curves = {
            m: pool_curves(
                [[curve_rows[r.models_dir, i] for i in curve_iterations(r, self.cfg.curve_every)] for r in runs[m]]
            )
            for m in CURVE_METHODS
        }
        sweep = [{"beta_base": b, **across_seeds([test_stats(r) for r in rs])} for b, rs in self.sweep_runs.items()]
        default, retrain = runs[self.default][0], self.retrain
        costs = self.costs(runs[self.default], retrain)
        title = f"{name}, {cfg.train_seeds} seed(s) pooled"
        written = {
            f"{name}_labels.png": lambda p: figures.plot_label_curve(curves, p, title),
            f"{name}_beta_sweep.png": lambda p: figures.plot_beta_sweep(sweep, p, f"{name}, {cfg.sweep_seeds} seed(s)"),
            f"{name}_covariate_shift.png": lambda p: figures.plot_covariate_shift(curves, p, title),
            f"{name}_train_cost.png": lambda p: figures.plot_train_cost(
                {"warm start": default.rows, f"retrain, {cfg.retrain_epochs} epochs": retrain.rows}, p, name
            ),
        }
        if self.task.position and self.task.draw_world:
            # Beside the expert, the training seed 0 runs of BC and of the default DAgger.
            visits = {"expert": expert.positions} | {
                m: tests[runs[m][0].models_dir].positions for m in ("bc", self.default)
            }
            written[f"{name}_visits.png"] = lambda p: figures.plot_visits(visits, self.task.draw_world, p, name)
        for file, plot in written.items():
            plot(out / file)
        return {
            "training_config": {k: v for k, v in asdict(self.base).items() if k not in NOT_SETTINGS},
            "default_method": self.default,
            "test_seeds": [0, cfg.test_episodes - 1],
            "methods": methods,
            "dagger_vs_bc": {m: versus(methods[m], methods["bc"]) for m in methods if m.startswith("dagger_")},
            "curves": {"episodes_per_seed": cfg.curve_episodes, "expert_states": len(states), **curves},
            "beta_sweep": sweep,
            "costs": costs,
            "figures": sorted(written),
        }

    def costs(self, defaults: list[Run], retrain: Run) -> dict[str, Any]:
        """Training time against dataset size, bytes per sample, wall times and, if asked for, env speed.

        Args:
            defaults: the default DAgger runs, one per training seed.
            retrain: the default run retrained from scratch every iteration.
        """
        cfg, size, last = self.cfg, self.base.image_size, defaults[0].rows[-1]
        costs = {
            "train_seconds_warm_start": [_cost(r) for r in defaults[0].rows],
            "train_seconds_retrain": [_cost(r) for r in retrain.rows],
            "retrain_epochs": cfg.retrain_epochs,
            "bytes_per_sample": last["dataset_bytes"] / last["dataset_samples"],
            "report_bytes_per_sample": 2 * size * size * 3,
            "report_bytes_assumption": "the report's code pickled two full RGB frames per sample; taken at this "
            f"run's image size, 2 x {size} x {size} x 3 bytes, as the README does",
            "default_runs": [
                {"seed": r.cfg.seed, "wall_seconds": r.wall_seconds, "resumed_after_iteration": r.resumed_after}
                for r in defaults
            ],
        }
        if self.task.speed_reference:
            rates = compare(self.task, cfg.speed_steps, cfg.speed_rounds, size)
            costs["steps_per_second"] = {
                "stock": statistics.median(rates[STOCK]),
                "ours": statistics.median(rates[OURS]),
                "steps": cfg.speed_steps,
                "rounds": cfg.speed_rounds,
            }
        return costs


def expert_states(task: str, played: Played, folder: Path) -> AggregatedDataset:
    """The states the expert visited in `played` (an evaluation with keep_states), with its labels.

    Kept as a dataset shard in `folder` so that common.train.mse scores policies on it exactly as
    training scores D.
    """
    images, labels = np.stack(played.images), np.stack(played.labels).astype(np.float32)
    dataset = AggregatedDataset(folder, task, images.shape[1:], labels.shape[1])
    dataset.aggregate(1, images, labels)
    return dataset


def scored(task: Task, model: Path, played: Played, states: AggregatedDataset, device: torch.device) -> dict[str, Any]:
    """A checkpoint's successes in `played`, and its error to the expert on its own states and on the expert's."""
    policy = load_policy(model, task)[0].to(device)
    return {
        "successes": sum(e.success for e in played.episodes),
        "episodes": len(played.episodes),
        "mse_own_states": played.mse,
        "mse_expert_states": mse(policy, states, np.arange(len(states)), device),
    }


def curve_row(
    task: Task, run: Run, iteration: int, played: Played, states: AggregatedDataset, device: torch.device
) -> dict[str, Any]:
    """A point of `run`'s curves: its model of `iteration` on the curve episodes and on the expert's states."""
    model = run.models_dir / f"model_{iteration}.pth"
    labels = run.rows[iteration - 1]["dataset_samples"]
    return {"iteration": iteration, "expert_labels": labels, **scored(task, model, played, states, device)}


def curve_iterations(run: Run, every: int) -> list[int]:
    """The iterations of `run` on its curves: every `every`'th and the last."""
    return sorted({*range(1, run.cfg.iterations + 1, every), run.cfg.iterations})


def _cost(row: dict[str, Any]) -> dict[str, Any]:
    """An iteration's training time with its dataset size."""
    return {k: row[k] for k in ("iteration", "dataset_samples", "train_seconds")}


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


def compared_settings(task: Task, cfg: Config) -> dict[str, DaggerConfig]:
    """--methods and --compare: each compared run's settings, by its label in the table."""
    base, settings = base_config(task, cfg), {}
    for method in cfg.method_names or [default_method(base)]:
        settings[method] = replace(base, **METHODS[method])
        if cfg.compare:
            run = settings[method]
            changed = replace(run, **changed_settings(run, cfg.compare, "--compare", PROG, "--train-seeds"))
            if settings_key(changed) == settings_key(run):
                raise ValueError(f"--compare changes no setting of {task.name} that the data or the weights depend on")
            settings[f"{method} {cfg.compare}"] = changed
    if cfg.push:  # the env refuses a push it cannot make, or has none: before any training
        try:
            task.make_env(**{**base.task_kwargs().env, "push": cfg.push}).close()
        except (TypeError, ValueError) as e:
            raise ValueError(f"--push {cfg.push:g}: {task.name}'s env cannot push ({e})") from None
    return settings


def compare_runs(cfg: Config) -> dict[str, Any]:
    """--methods and --compare: train the compared runs of every task, test them, print a table per task.

    A run's CPU seconds are those its training process spent, summed over its iterations (the
    cpu_seconds of each metrics row). They leave out the time other work held the core, but not
    the slowdown of sharing its caches, so compare runs trained side by side in the same call.
    Each run's best.pth, and the expert, play the test episodes in the env the run's own settings
    make, pushed or not. Drift is a policy's mean squared error to the expert's labels on the
    states it visits itself ("own") and on those the expert visits in the same episodes ("expert's").

    Returns:
        Per task, every number printed, and the curves with --curves, as --json writes them.
    """
    settings = {name: compared_settings(load_task(name), cfg) for name in cfg.task_names}  # all checked first
    # Read before training: bench.run's own curves go beside the compared ones where they have the same settings.
    committed = read_results(DOCS_RESULTS / "results.json")["tasks"] if cfg.curves else {}
    results = {}
    for name, labelled in settings.items():
        runs = train_seeds(name, labelled, cfg.train_seeds, Path(cfg.work_dir), runner(cfg))
        for run in (run for label_runs in runs.values() for run in label_runs):
            if any(row.get("cpu_seconds") is None for row in run.rows):
                raise ValueError(f"{run.models_dir}: trained before CPU seconds were recorded; delete {run.name}")
        results[name] = compare_task(load_task(name), cfg, runs)
        print_comparison(name, cfg, results[name])
        if cfg.curves:
            draw_compared_curves(name, cfg, results[name]["curves"], same_curves(committed.get(name), cfg))
        if cfg.json:  # after each task, so that a later task's failure keeps the numbers so far
            with output_of("--json", cfg.json):
                atomic_write_bytes(cfg.json, (json.dumps(results, indent=2) + "\n").encode())
    return results


def same_curves(entry: dict[str, Any] | None, cfg: Config) -> dict[str, Any]:
    """The curves of a committed results entry, where they were scored as this comparison scores its own."""
    keys = ("quick", "train_seeds", "curve_every", "curve_episodes", "threads_per_run")
    if not entry or cfg.training or any(entry.get("config", {}).get(k) != getattr(cfg, k) for k in keys):
        return {}
    return entry.get("curves", {})


def compare_task(task: Task, cfg: Config, runs: dict[str, list[Run]]) -> dict[str, Any]:
    """The numbers of a comparison of one task: its runs, by label, on each test (and on the curves)."""
    tests = {"unpushed": {}} | ({f"pushed {cfg.push:g} m": {"push": cfg.push}} if cfg.push else {})
    device, wanted = resolve_device(cfg.device), {}  # what to play, each once, by a hash of what it is

    def want(run: Run, push: dict[str, float], model: str, episodes: int) -> tuple[str, str]:
        """The keys of `model`'s evaluation in `run`'s env, and of the expert's there, which keeps its states."""
        kwargs, keys = run.cfg.task_kwargs(), []
        for path in (str(run.models_dir / model), ""):
            e = Evaluation(
                task.name, kwargs.env | push, kwargs.expert, path, tuple(range(episodes)), not path, cfg.device
            )
            keys.append(hashlib.sha256(json.dumps(asdict(e), sort_keys=True).encode()).hexdigest()[:16])
            wanted.setdefault(keys[-1], e)
        return keys[0], keys[1]

    tested = {
        (label, test): [want(run, push, "best.pth", cfg.test_episodes) for run in label_runs]
        for label, label_runs in runs.items()
        for test, push in tests.items()
    }
    on_curves = {
        label: [
            [(i, want(run, {}, f"model_{i}.pth", cfg.curve_episodes)) for i in curve_iterations(run, cfg.curve_every)]
            for run in label_runs
        ]
        for label, label_runs in runs.items()
        if cfg.curves
    }
    played = dict(zip(wanted, play_all([*wanted.values()], cfg.evaluation_processes, cfg.threads_per_run), strict=True))
    with tempfile.TemporaryDirectory(prefix="expert-states-") as folder:
        states = {  # the expert's, per env, to score the policies on; a dataset holds its samples in memory
            key: expert_states(task.name, played[key], Path(folder) / key) for key, e in wanted.items() if e.keep_states
        }
    rows = {
        label: {
            test: [
                {"seed": run.cfg.seed, "cpu_seconds": sum(row["cpu_seconds"] for row in run.rows)}
                | scored(task, Path(wanted[m].model), played[m], states[x], device)
                for run, (m, x) in zip(runs[label], tested[label, test], strict=True)
            ]
            for test in tests
        }
        for label in runs
    }
    expert = {  # per label: a label whose settings change the env has an expert of its own there
        label: {test: sum(e.success for e in played[tested[label, test][0][1]].episodes) for test in tests}
        for label in runs
    }
    curves = {
        label: pool_curves(
            [
                [curve_row(task, run, i, played[m], states[x], device) for i, (m, x) in points]
                for run, points in zip(runs[label], per_seed, strict=True)
            ]
        )
        for label, per_seed in on_curves.items()
    }
    return {"training": cfg.training, "test_episodes": cfg.test_episodes, "expert": expert, "runs": rows} | (
        {"curves": curves} if cfg.curves else {}
    )


def print_comparison(name: str, cfg: Config, result: dict[str, Any]) -> None:
    """A comparison's table of one task: per run label and test, CPU seconds, successes and drift."""
    n = cfg.test_episodes
    experts = {label: ", ".join(f"{t} {won}/{n}" for t, won in by.items()) for label, by in result["expert"].items()}
    alike = len(set(experts.values())) == 1
    expert = next(iter(experts.values())) if alike else "; ".join(f"{label}: {c}" for label, c in experts.items())
    print(
        f"\n{name}: {n} test episodes per run (seeds 0-{n - 1}), {cfg.threads_per_run} torch thread(s); expert {expert}"
    )
    print(
        f"{'training':<30} {'test':<14} {'CPU s':>6} {'successes per seed':<22} {'pooled':>6} {'Wilson 95%':<15} drift"
    )
    for label, by_test in result["runs"].items():
        for test, per_seed in by_test.items():
            won = [r["successes"] for r in per_seed]
            low, high = wilson_interval(sum(won), n * len(won))
            cpu, own, theirs = (statistics.mean(r[k] for r in per_seed) for k in ("cpu_seconds", *MSE_KEYS))
            print(
                f"{label:<30} {test:<14} {cpu:>6.1f} {' '.join(f'{w}/{n}' for w in won):<22} "
                f"{sum(won) / (n * len(won)):>6.3f} [{low:.3f}, {high:.3f}] {own:.4f} own / {theirs:.4f} expert's"
            )


def draw_compared_curves(
    name: str, cfg: Config, curves: dict[str, list[dict[str, Any]]], committed: dict[str, Any]
) -> None:
    """Print and draw a comparison's label curves of one task, beside `committed` curves of other methods."""
    shown = {m: rows for m, rows in committed.items() if isinstance(rows, list) and m not in curves} | curves
    print(f"label curves, success rate at each count of expert labels ({cfg.curve_episodes} episodes per seed):")
    for label, rows in shown.items():
        print(f"{label:<30} " + " ".join(f"{r['expert_labels']}:{r['success_rate']:.2f}" for r in rows))
    path = Path(cfg.curves)
    if len(cfg.task_names) > 1:
        path = path.with_stem(f"{path.stem}_{name}")
    others = ", the others from bench.run" if len(shown) > len(curves) else ""
    with output_of("--curves", path):
        figures.plot_label_curve(shown, path, f"{name}: {', '.join(curves)} here{others}")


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
