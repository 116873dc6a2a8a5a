"""What path2d's default run costs, against a cheaper one: CPU seconds and held-out success, seed by seed.

    python -m bench.path2d_cpu_cost                                   # the default against --train-steps 300
    python -m bench.path2d_cpu_cost --cheaper "--train-steps 200 --lr 3e-4" --seeds 5

Both are path2d.dagger_path2d's default command, the second with --cheaper's flags on top. Each
training seed of each is a run in the benchmark's cache (bench/cache.py), trained the way
bench.run trains: --jobs processes of one torch thread each, a rerun reusing what is complete.
Then each run's best.pth plays the held-out test episodes, seeds 0..N-1, in --jobs processes of one
torch thread each (bench/evaluation.py).

A run's CPU seconds are those its training process spent, summed over its iterations (the
cpu_seconds of each metrics row: collection, training and validation). They leave out the time
other work held the core, but not the slowdown of sharing the core's caches or its hyperthread
sibling, so compare runs trained side by side in the same call, as this script does when the
cache holds neither.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import statistics
from dataclasses import dataclass, replace

from bench.cache import Run, settings_key
from bench.evaluation import Evaluation, play_all
from bench.jobs import TrainingError, changed_settings, train_seeds, usable_cores
from bench.stats import wilson_interval
from common.checkpoint import CheckpointError
from common.cli import arg, check_minimum, guarded, parse_config
from common.dagger import check_test_episodes
from common.dataset import DatasetError
from path2d.dagger_path2d import Config as Path2DConfig
from path2d.task import TASK

PROG = "python -m bench.path2d_cpu_cost"


@dataclass
class Config:
    """CPU cost and held-out success of path2d's default training run and of a cheaper one."""

    cheaper: str = arg("--train-steps 300", "training flags of the cheaper run, on top of the default command")
    seeds: int = arg(3, "training seeds 0..S-1 of each")
    test_episodes: int = arg(200, "held-out test episodes per policy, seeds 0..N-1")
    work_dir: str = arg("data/bench", "cache of training runs, one folder per run (shared with bench.run)")
    jobs: int = arg(
        0, f"training runs, then tests, at once, one thread each (0: the usable cores, here {usable_cores()})"
    )

    def __post_init__(self) -> None:
        check_minimum(self, 1, "seeds", "test_episodes")
        check_minimum(self, 0, "jobs")
        check_test_episodes(self.test_episodes)
        self.jobs = self.jobs or usable_cores()

    def training(self) -> dict[str, Path2DConfig]:
        """The two training configs, by name: the default, and the default with --cheaper's flags."""
        default = Path2DConfig()
        cheaper = replace(default, **changed_settings(Path2DConfig, self.cheaper, "--cheaper", PROG))
        if settings_key(cheaper) == settings_key(default):
            raise ValueError("--cheaper changes no setting that the data or the weights depend on")
        return {"default": default, self.cheaper: cheaper}


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)

    def test(run: Run) -> Evaluation:
        env, expert = run.cfg.task_kwargs()[:2]
        return Evaluation(TASK.name, env, expert, str(run.models_dir / "best.pth"), tuple(range(cfg.test_episodes)))

    runs = train_seeds(TASK.name, cfg.training(), cfg.seeds, Path(cfg.work_dir), cfg.jobs, threads=1)
    every = [run for setting_runs in runs.values() for run in setting_runs]
    for run in every:
        if any("cpu_seconds" not in row for row in run.rows):
            raise ValueError(f"{run.models_dir}: trained before CPU seconds were recorded; delete {run.name}")
    played = play_all([test(run) for run in every], cfg.jobs, threads=1)
    wins_of = {run.models_dir: sum(e.success for e in p.episodes) for run, p in zip(every, played, strict=True)}

    print(f"\n{cfg.test_episodes} test episodes per run (seeds 0-{cfg.test_episodes - 1}); one torch thread per run")
    print(f"{'training':<34} {'CPU s per seed':<24} {'mean':>6} {'successes per seed':<22} {'pooled':>8}  Wilson 95%")
    for name, setting_runs in runs.items():
        cpu = [sum(row["cpu_seconds"] for row in run.rows) for run in setting_runs]
        wins = [wins_of[run.models_dir] for run in setting_runs]
        total, n = sum(wins), cfg.test_episodes * len(wins)
        low, high = wilson_interval(total, n)
        print(
            f"{name:<34} {' '.join(f'{c:.0f}' for c in cpu):<24} {statistics.mean(cpu):>6.0f} "
            f"{' '.join(f'{w}/{cfg.test_episodes}' for w in wins):<22} {total / n:>8.3f}  [{low:.3f}, {high:.3f}]"
        )


if __name__ == "__main__":
    guarded(main, (ValueError, KeyError, OSError, CheckpointError, DatasetError, TrainingError), PROG)
