"""What bench.run measures of one task's trained runs: tests, label curves, drift, the beta sweep and costs."""

from __future__ import annotations

import functools
import statistics
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench import figures
from bench.cache import NOT_SETTINGS, Run, load
from bench.env_speed import OURS, STOCK, compare
from bench.evaluation import Evaluation, Played
from bench.probes import describe
from bench.settings import CURVE_METHODS, Config, RunPlan, base_config, default_method
from bench.stats import across_seeds, pool_curves, versus
from common.checkpoint import load_policy
from common.dataset import AggregatedDataset
from common.rollout import resolve_device
from common.task import Task
from common.train import mse

MSE_KEYS = ("mse_own_states", "mse_expert_states")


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
        test_stats = functools.partial(_test_stats, tests)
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
        costs = self.costs(runs[self.default], self.retrain)
        visits = {"expert": expert.positions} | {
            m: tests[runs[m][0].models_dir].positions for m in ("bc", self.default)
        }
        written = self.draw(curves, sweep, visits, out)
        return {
            "training_config": {k: v for k, v in asdict(self.base).items() if k not in NOT_SETTINGS},
            "default_method": self.default,
            "test_seeds": [0, cfg.test_episodes - 1],
            "methods": methods,
            "dagger_vs_bc": {m: versus(methods[m], methods["bc"]) for m in methods if m.startswith("dagger_")},
            "curves": {"episodes_per_seed": cfg.curve_episodes, "expert_states": len(states), **curves},
            "beta_sweep": sweep,
            "costs": costs,
            "figures": written,
        }

    def draw(self, curves: dict[str, Any], sweep: list[dict[str, Any]], visits: dict[str, Any], out: Path) -> list[str]:
        """Draw the task's figures into `out`: label curves, beta sweep, drift, training cost and, where the task
        draws its world, the visits of the expert and of seed 0 of BC and of the default DAgger; return their names."""
        name, cfg, default = self.task.name, self.cfg, self.runs[self.default][0]
        title = f"{name}, {cfg.train_seeds} seed(s) pooled"
        written = {
            f"{name}_labels.png": lambda p: figures.plot_label_curve(curves, p, title),
            f"{name}_beta_sweep.png": lambda p: figures.plot_beta_sweep(sweep, p, f"{name}, {cfg.sweep_seeds} seed(s)"),
            f"{name}_covariate_shift.png": lambda p: figures.plot_covariate_shift(curves, p, title),
            f"{name}_train_cost.png": lambda p: figures.plot_train_cost(
                {"warm start": default.rows, f"retrain, {cfg.retrain_epochs} epochs": self.retrain.rows}, p, name
            ),
        }
        if self.task.position and self.task.draw_world:
            written[f"{name}_visits.png"] = lambda p: figures.plot_visits(visits, self.task.draw_world, p, name)
        for file, plot in written.items():
            plot(out / file)
        return sorted(written)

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


def _test_stats(tests: dict[Path, Played], run: Run) -> dict[str, Any]:
    """A run's best.pth on the test episodes, with the run's name and wall time."""
    return {
        "seed": run.cfg.seed,
        **describe(tests[run.models_dir].episodes),
        "run": run.name,
        "wall_seconds": run.wall_seconds,
        "resumed_after_iteration": run.resumed_after,
    }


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
