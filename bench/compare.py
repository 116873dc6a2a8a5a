"""bench.run --methods and --compare: train the compared runs, test them, print and draw the comparison."""

from __future__ import annotations

import hashlib
import json
import statistics
import tempfile
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import torch

from bench import figures
from bench.cache import Run, settings_key
from bench.evaluation import Evaluation, Played, play_all
from bench.jobs import changed_settings, train_seeds
from bench.measure import MSE_KEYS, curve_iterations, curve_row, expert_states, scored
from bench.report import read_results
from bench.settings import DOCS_RESULTS, METHODS, PROG, Config, base_config, default_method, runner
from bench.stats import pool_curves, wilson_interval
from common.dataset import AggregatedDataset
from common.fileio import atomic_write_bytes, output_of
from common.rollout import resolve_device
from common.settings import DaggerConfig
from common.task import Task, load_task

EFFORT_KEYS = ("expert_labels", "expert_steps", "takeovers")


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


class _Plays:
    """The evaluations a comparison plays, each once, by a hash of what it is.

    Args:
        task: the task's name.
        device: where the policies play.
    """

    def __init__(self, task: str, device: str) -> None:
        self.task, self.device = task, device
        self.wanted: dict[str, Evaluation] = {}

    def want(self, run: Run, push: dict[str, float], model: str, episodes: int) -> tuple[str, str]:
        """The keys of `model`'s evaluation in `run`'s env, and of the expert's there, which keeps its states."""
        kwargs, keys = run.cfg.task_kwargs(), []
        for path in (str(run.models_dir / model), ""):
            seeds = tuple(range(episodes))
            e = Evaluation(self.task, kwargs.env | push, kwargs.expert, path, seeds, not path, self.device)
            keys.append(hashlib.sha256(json.dumps(asdict(e), sort_keys=True).encode()).hexdigest()[:16])
            self.wanted.setdefault(keys[-1], e)
        return keys[0], keys[1]


def effort(rows: list[dict[str, Any]]) -> dict[str, int | None]:
    """The expert's effort over a run's iterations: the steps it labelled, those it drove alone, its takeovers.

    None where a row of a run saved before that count existed lacks it.
    """
    return {key: sum(row[key] for row in rows) if all(key in row for row in rows) else None for key in EFFORT_KEYS}


def compare_task(task: Task, cfg: Config, runs: dict[str, list[Run]]) -> dict[str, Any]:
    """The numbers of a comparison of one task: its runs, by label, on each test (and on the curves)."""
    tests = {"unpushed": {}} | ({f"pushed {cfg.push:g} m": {"push": cfg.push}} if cfg.push else {})
    device, plays = resolve_device(cfg.device), _Plays(task.name, cfg.device)
    want, wanted = plays.want, plays.wanted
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
                | effort(run.rows)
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
    curves = _pooled_curves(task, runs, on_curves, played, states, device)
    return {"training": cfg.training, "test_episodes": cfg.test_episodes, "expert": expert, "runs": rows} | (
        {"curves": curves} if cfg.curves else {}
    )


def _pooled_curves(
    task: Task,
    runs: dict[str, list[Run]],
    on_curves: dict[str, list[list[tuple[int, tuple[str, str]]]]],
    played: dict[str, Played],
    states: dict[str, AggregatedDataset],
    device: torch.device,
) -> dict[str, list[dict[str, Any]]]:
    """Each label's curve points, pooled over its seeds: per seed, (iteration, (model's key, expert's key))."""
    return {
        label: pool_curves(
            [
                [curve_row(task, run, i, played[m], states[x], device) for i, (m, x) in points]
                for run, points in zip(runs[label], per_seed, strict=True)
            ]
        )
        for label, per_seed in on_curves.items()
    }


def print_comparison(name: str, cfg: Config, result: dict[str, Any]) -> None:
    """A comparison's table of one task: per run label and test, CPU seconds, successes and drift."""
    n = cfg.test_episodes
    experts = {label: ", ".join(f"{t} {won}/{n}" for t, won in by.items()) for label, by in result["expert"].items()}
    alike = len(set(experts.values())) == 1
    expert = next(iter(experts.values())) if alike else "; ".join(f"{label}: {c}" for label, c in experts.items())
    print(
        f"\n{name}: {n} test episodes per run (seeds 0-{n - 1}), {cfg.threads_per_run} torch thread(s); expert {expert}"
    )
    print("the expert's effort per run: the steps it labelled, those it drove alone, its takeovers (means over seeds)")
    print(
        f"{'training':<30} {'test':<14} {'CPU s':>6} {'labels':>7} {'drove':>7} {'takeovers':>9} "
        f"{'successes per seed':<22} {'pooled':>6} {'Wilson 95%':<15} drift"
    )
    for label, by_test in result["runs"].items():
        for test, per_seed in by_test.items():
            won = [r["successes"] for r in per_seed]
            low, high = wilson_interval(sum(won), n * len(won))
            cpu, own, theirs = (statistics.mean(r[k] for r in per_seed) for k in ("cpu_seconds", *MSE_KEYS))
            labels, drove, takeovers = (_mean_of(per_seed, key) for key in EFFORT_KEYS)
            print(
                f"{label:<30} {test:<14} {cpu:>6.1f} {labels:>7} {drove:>7} {takeovers:>9} "
                f"{' '.join(f'{w}/{n}' for w in won):<22} "
                f"{sum(won) / (n * len(won)):>6.3f} [{low:.3f}, {high:.3f}] {own:.4f} own / {theirs:.4f} expert's"
            )


def _mean_of(per_seed: list[dict[str, Any]], key: str) -> str:
    """The mean of a count over the seeds, as printed: "-" where a run has none."""
    values = [r[key] for r in per_seed]
    return "-" if None in values else f"{statistics.mean(values):.0f}"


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
