"""Does DAgger beat behaviour cloning on the Franka when the arm is pushed? Success and drift, pushed and not.

    python -m bench.franka_push                        # BC and DAgger, 3 training seeds each, a 10 cm push
    python -m bench.franka_push --push 0.05 --seeds 1 --test-episodes 50
    python -m bench.franka_push --methods bc --json bc.json   # one method: a process per method uses more cores
    python -m bench.franka_push --training "--success placed" --push 0   # placed, not near; no push

Both methods are franka_pick.dagger_franka's default command, with --training's flags on top
(its env settings, such as --success, hold for the test episodes too; the settings that define a
method, such as --mixing, are refused); behaviour cloning (BC) has beta = 1
in every iteration, so the expert drives all the collection, with the same iterations, steps and
expert labels, as bench.run trains it. Each training seed of each is a run in the benchmark's
cache (bench/cache.py, shared with bench.run), trained by --jobs processes of one torch thread.
Training is never pushed.

Each run's best.pth then plays the test episodes (seeds 0..N-1) twice: unpushed, and pushed
(FrankaPickEnv(push=P): the end effector moves P metres at a step and in a horizontal direction
drawn from the episode's seed, whatever the policy commands), so every policy meets the same
pushes; --push 0 plays them unpushed only. The expert plays them too.

Drift: the mean squared error of the policy's actions against the expert's labels, on the states
the policy visits itself ("own") and on those the expert visits in the same episodes ("expert's").
A policy whose own states are where it errs more than on the expert's has drifted off the
expert's state distribution: covariate shift, which DAgger's data is meant to cover.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import json
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
import torch

from bench import figures
from bench.cache import Run
from bench.jobs import TrainingError, changed_settings, train_locally, train_seeds, usable_cores
from bench.probes import Probe
from bench.report import read_results
from bench.run import METHODS
from bench.stats import pool_curves, wilson_interval
from common.checkpoint import CheckpointError, load_policy
from common.cli import arg, check_minimum, guarded, parse_config
from common.dagger import check_test_episodes
from common.dataset import DatasetError
from common.fileio import atomic_write_bytes
from common.rollout import evaluate, expert_actor, policy_actor
from franka_pick.dagger_franka import Config as FrankaConfig
from franka_pick.env import MAX_EE_STEP, PUSH_STEPS
from franka_pick.task import TASK

PROG = "python -m bench.franka_push"
# As bench.run's defaults (--curve-every, --curve-episodes), so the curves can be drawn together.
CURVE_EVERY, CURVE_EPISODES = 3, 50
COMMITTED_RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "results.json"


@dataclass
class Config:
    """BC against DAgger on the Franka, with and without a push at test time."""

    push: float = arg(0.1, "how far the end effector is pushed once per test episode, metres (0: no pushed test)")
    training: str = arg("", 'training flags of both methods, on top of the default command, e.g. "--success placed"')
    methods: str = arg("bc,dagger_blend", f"comma-separated methods to compare, of {', '.join(METHODS)}")
    seeds: int = arg(3, "training seeds 0..S-1 per method")
    test_episodes: int = arg(200, "test episodes per policy and push, seeds 0..N-1")
    work_dir: str = arg("data/bench", "cache of training runs, one folder per run (shared with bench.run)")
    jobs: int = arg(0, f"training runs at once, one thread each (0: the usable cores, here {usable_cores()})")
    json: str = arg("", "also write every number to this JSON file")
    curves: str = arg(
        "",
        "also draw test success against expert labels into this PNG: every 3rd iteration's model and the last, "
        "on test episodes 0-49, unpushed, as bench.run scores its curves; beside them, bench.run's committed "
        "curves (docs/results/results.json) of the methods not trained here",
    )

    def __post_init__(self) -> None:
        check_minimum(self, 1, "seeds", "test_episodes")
        check_minimum(self, 0, "jobs")
        if not 0 <= self.push <= PUSH_STEPS * MAX_EE_STEP:
            raise ValueError(f"--push must be in [0, {PUSH_STEPS * MAX_EE_STEP:g}] metres, got {self.push}")
        check_test_episodes(self.test_episodes)
        self.jobs = self.jobs or usable_cores()
        unknown = sorted(set(self.method_names) - set(METHODS))
        if unknown or not self.method_names:
            raise ValueError(f"--methods must name some of {', '.join(METHODS)}, got {self.methods!r}")

    @property
    def method_names(self) -> list[str]:
        """The methods asked for, in order."""
        return list(dict.fromkeys(name for name in self.methods.split(",") if name))


class PushTest:
    """The test episodes at one push: each policy's, and the expert's states to score it on."""

    def __init__(self, training: FrankaConfig, push: float, seeds: range) -> None:
        kwargs = training.task_kwargs()
        self.env = TASK.make_env(**{**kwargs.env, "push": push})
        self.seeds = seeds
        # The FSM reads its phase off each state, so one serves all.
        self.labeller = TASK.make_expert(self.env, **kwargs.expert)
        probe = Probe(expert_actor(self.labeller), self.labeller, keep_states=True)
        self.expert = evaluate(self.env, TASK, probe, seeds)
        self.expert_images, self.expert_labels = np.stack(probe.images), np.stack(probe.labels)

    def score(self, policy: torch.nn.Module) -> dict[str, Any]:
        """Successes of `policy`, and its MSE to the expert on its own states and on the expert's."""
        device = torch.device("cpu")
        probe = Probe(policy_actor(policy, device), self.labeller)
        successes = sum(e.success for e in evaluate(self.env, TASK, probe, self.seeds))
        with torch.no_grad():
            policy.eval()
            images = self.expert_images
            predicted = torch.cat([policy(torch.from_numpy(images[i : i + 256])) for i in range(0, len(images), 256)])
        return {
            "successes": successes,
            "mse_own_states": probe.mse,
            "mse_expert_states": float(((predicted.numpy() - self.expert_labels) ** 2).mean()),
        }


def pooled(successes: list[int], episodes: int) -> str:
    """`k/n (rate, Wilson 95% low-high)` of the seeds together."""
    k, n = sum(successes), episodes * len(successes)
    low, high = wilson_interval(k, n)
    return f"{k}/{n} ({k / n:.1%}, {low:.1%}-{high:.1%})"


def label_curves(
    runs: dict[str, list[Run]], test: PushTest, committed: dict[str, Any], path: Path
) -> dict[str, list[dict[str, Any]]]:
    """Each method's pooled success against expert labels on `test`, drawn into `path` beside the
    `committed` curves (bench.run's) of the other methods."""
    curves = {}
    for method, method_runs in runs.items():
        per_seed = []
        for run in method_runs:
            iterations = sorted({*range(1, run.cfg.iterations + 1, CURVE_EVERY), run.cfg.iterations})
            per_seed.append([curve_point(run, i, test) for i in iterations])
        curves[method] = pool_curves(per_seed)
    shown = {m: rows for m, rows in committed.items() if isinstance(rows, list) and m not in curves} | curves
    print(f"\nlabel curves, success rate at each count of expert labels ({CURVE_EPISODES} episodes per seed):")
    for method, rows in shown.items():
        print(f"{method:<14} " + " ".join(f"{r['expert_labels']}:{r['success_rate']:.2f}" for r in rows))
    figures.plot_label_curve(shown, path, f"{TASK.name}: {', '.join(curves)} here, the others from bench.run")
    return curves


def curve_point(run: Run, iteration: int, test: PushTest) -> dict[str, Any]:
    """`run`'s model of `iteration` on the curve episodes, as bench.run's curve rows."""
    scores = test.score(load_policy(run.models_dir / f"model_{iteration}.pth", TASK)[0])
    return {
        "iteration": iteration,
        "expert_labels": run.rows[iteration - 1]["dataset_samples"],
        "successes": scores["successes"],
        "episodes": CURVE_EPISODES,
        "mse_own_states": scores["mse_own_states"],
        "mse_expert_states": scores["mse_expert_states"],
    }


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    changes = changed_settings(FrankaConfig(), cfg.training, "--training", PROG, "--seeds")
    for method in cfg.method_names:
        clash = sorted(set(changes) & set(METHODS[method]))
        if clash:
            raise ValueError(f"--training sets {', '.join(clash)}, which the method {method} sets")
    base = replace(FrankaConfig(), **changes)
    # Read before any training, so that a results file that cannot be read stops the call at once.
    committed_curves = read_results(COMMITTED_RESULTS)["tasks"].get(TASK.name, {}).get("curves", {})
    settings = {m: replace(base, **METHODS[m]) for m in cfg.method_names}
    runs = train_seeds(
        TASK.name, settings, cfg.seeds, Path(cfg.work_dir), partial(train_locally, parallel=cfg.jobs, threads=1)
    )

    torch.set_num_threads(1)
    seeds = range(cfg.test_episodes)
    pushes = {"unpushed": PushTest(base, 0.0, seeds)}
    if cfg.push:
        pushes[f"pushed {cfg.push:g} m"] = PushTest(base, cfg.push, seeds)
    result: dict[str, Any] = {
        "push": cfg.push,
        "training": cfg.training,
        "test_episodes": cfg.test_episodes,
        "expert": {},
        "methods": {},
    }
    print(f"\n{cfg.test_episodes} test episodes per policy (seeds 0-{cfg.test_episodes - 1}), one torch thread")
    for name, episodes in pushes.items():
        result["expert"][name] = sum(e.success for e in episodes.expert)
        print(f"FSM expert, {name}: {result['expert'][name]}/{cfg.test_episodes}")
    header = f"{'method':<12} {'test':<16} {'successes per seed':<24} {'pooled (Wilson 95%)':<28} MSE own / expert's"
    print(header)
    for method, method_runs in runs.items():
        scores = {name: [] for name in pushes}
        for run in method_runs:
            policy = load_policy(run.models_dir / "best.pth", TASK)[0]
            for name, episodes in pushes.items():
                scores[name].append(episodes.score(policy))
        result["methods"][method] = scores
        for name, per_seed in scores.items():
            wins = [s["successes"] for s in per_seed]
            own = np.mean([s["mse_own_states"] for s in per_seed])
            theirs = np.mean([s["mse_expert_states"] for s in per_seed])
            print(
                f"{method:<12} {name:<16} {' '.join(f'{w}/{cfg.test_episodes}' for w in wins):<24} "
                f"{pooled(wins, cfg.test_episodes):<28} {own:.4f} / {theirs:.4f}"
            )
    if cfg.curves:
        # The expert's states of the curve episodes alone, as bench.run scores its curves.
        curve_test = PushTest(base, 0.0, range(CURVE_EPISODES))
        result["curves"] = label_curves(runs, curve_test, committed_curves, Path(cfg.curves))
        curve_test.env.close()
    for episodes in pushes.values():
        episodes.env.close()
    if cfg.json:
        atomic_write_bytes(cfg.json, (json.dumps(result, indent=2) + "\n").encode())


if __name__ == "__main__":
    guarded(main, (ValueError, OSError, CheckpointError, DatasetError, TrainingError), PROG)
