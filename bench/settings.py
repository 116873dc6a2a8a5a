"""bench.run's flags, and the training runs a call plans from them: the methods, the beta sweep, the retrain run."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

from bench.cache import place, settings_key
from bench.jobs import Job, Runner, changed_settings, train_locally, usable_cores
from common.cli import arg, check_minimum, check_names
from common.dagger import check_test_episodes
from common.fileio import check_folder_writable, check_writable
from common.rollout import resolve_device
from common.settings import DaggerConfig
from common.task import ROOT, Task, load_task, task_names

PROG = "python -m bench.run"
DOCS_RESULTS = ROOT / "docs" / "results"  # the default --out, whose tables README.md and docs/RESULTS.md show
LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray binds 127.0.0.1, as it does on a laptop
METHODS = {  # name -> what it changes in the task's default training config
    "bc": {"beta_schedule": "constant", "beta_base": 1.0, "gate_threshold": 0.0},
    # The report's DAgger: the mixture always acts, whatever gate the task's default has.
    "dagger_blend": {"mixing": "blend", "gate_threshold": 0.0},
    "dagger_switch": {"mixing": "switch", "gate_threshold": 0.0},
    # The gated expert (common/gates.py): the expert takes over for 5 steps whenever the action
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
