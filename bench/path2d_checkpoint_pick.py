"""Whether a finer pick of path2d's best checkpoint scores better on the test episodes than the run's own pick.

    python -m bench.path2d_checkpoint_pick                       # 3 seeds, models from iteration 8, 200 episodes
    python -m bench.path2d_checkpoint_pick --val-episodes 500 --first 12

A run picks best.pth by its validation success over --val-episodes (50 by default) after each
iteration. This scores each default run's models of iteration --first onwards over more
validation episodes (the same seeds from VALIDATION_SEED on, extended), picks the best (ties go
to the smaller mean final error, then the later iteration), and plays both picks on the test
episodes, seeds 0..N-1. Last, the pick across seeds: the best of all the seeds' models by the
same rule (ties then go to the smaller seed), which is the run a user would keep after training
--seeds seeds; no test episode plays a part in any pick. The runs come from the benchmark's
cache (bench/cache.py), trained as bench.run trains them where it lacks them; the evaluations
play in --jobs processes of one torch thread each (bench/evaluation.py).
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

from bench.cache import Run
from bench.evaluation import Evaluation, play_all
from bench.jobs import TrainingError, Workers, train_seeds, usable_cores
from bench.stats import wilson_interval
from common.checkpoint import CheckpointError
from common.cli import arg, check_minimum, guarded, parse_config
from common.dagger import VALIDATION_SEED, check_test_episodes
from common.dataset import DatasetError
from common.run_files import MANIFEST_FILE
from path2d.dagger_path2d import Config as Path2DConfig
from path2d.task import TASK

PROG = "python -m bench.path2d_checkpoint_pick"


@dataclass
class Config:
    """path2d's best checkpoint picked over more validation episodes, against the run's own pick."""

    seeds: int = arg(3, "training seeds 0..S-1 of the default run")
    first: int = arg(8, "the first iteration whose model may be picked")
    val_episodes: int = arg(200, "validation episodes per model")
    test_episodes: int = arg(200, "held-out test episodes per pick, seeds 0..N-1")
    work_dir: str = arg("data/bench", "cache of training runs, one folder per run (shared with bench.run)")
    jobs: int = arg(
        0, f"training runs and evaluations at once, one thread each (0: the usable cores, here {usable_cores()})"
    )

    def __post_init__(self) -> None:
        check_minimum(self, 1, "seeds", "first", "val_episodes", "test_episodes")
        check_minimum(self, 0, "jobs")
        check_test_episodes(self.test_episodes)
        if self.first > Path2DConfig().iterations:
            raise ValueError(f"--first must be at most the run's {Path2DConfig().iterations} iterations")
        self.jobs = self.jobs or usable_cores()


def main(argv: list[str] | None = None) -> None:
    """Parse the command line (sys.argv when None), train what the cache lacks, print both picks' test scores."""
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    default = replace(Path2DConfig(), progress=False)
    env, expert = Path2DConfig().task_kwargs()[:2]

    def on(model: Path, seeds: range) -> Evaluation:
        return Evaluation(TASK.name, env, expert, str(model), tuple(seeds))

    val_seeds = range(VALIDATION_SEED, VALIDATION_SEED + cfg.val_episodes)
    picks: dict[Path, tuple[int, float, int]] = {}  # models folder -> (successes, -error sum, iteration) of the best
    with Workers(cfg.jobs, 1) as workers:
        runs = train_seeds(TASK.name, {"default": default}, cfg.seeds, Path(cfg.work_dir), workers)["default"]
        candidates = [(run, i) for run in runs for i in range(cfg.first, run.cfg.iterations + 1)]
        scored = list(play_all([on(run.models_dir / f"model_{i}.pth", val_seeds) for run, i in candidates], workers))
        for (run, i), played in zip(candidates, scored, strict=True):
            rank = (sum(e.success for e in played.episodes), -sum(e.final_error for e in played.episodes), i)
            picks[run.models_dir] = max(picks.get(run.models_dir, rank), rank)
        test_models = [run.models_dir / "best.pth" for run in runs]
        test_models += [run.models_dir / f"model_{picks[run.models_dir][2]}.pth" for run in runs]
        tests = list(play_all([on(model, range(cfg.test_episodes)) for model in test_models], workers))
    across = max(runs, key=lambda run: (*picks[run.models_dir][:2], -run.cfg.seed))

    def own_pick(run: Run) -> int:
        return json.loads((run.models_dir / MANIFEST_FILE).read_text())["best_iteration"]

    wins = [sum(e.success for e in t.episodes) for t in tests]
    n = cfg.test_episodes
    print(f"\n{n} test episodes per pick (seeds 0-{n - 1}); {cfg.val_episodes} validation episodes per model")
    print(f"{'seed':<5} {'own pick':>8} {'its test':>9}   {'finer pick':>10} {'its validation':>15} {'its test':>9}")
    for run, own, finer in zip(runs, wins[: len(runs)], wins[len(runs) :], strict=True):
        successes, _, iteration = picks[run.models_dir]
        print(
            f"{run.cfg.seed:<5} {own_pick(run):>8} {own:>5}/{n}   {iteration:>10} "
            f"{successes:>10}/{cfg.val_episodes} {finer:>5}/{n}"
        )
    for name, k in (("own pick", sum(wins[: len(runs)])), ("finer pick", sum(wins[len(runs) :]))):
        low, high = wilson_interval(k, n * len(runs))
        print(f"{name:<11} {k}/{n * len(runs)}  Wilson 95% [{low:.3f}, {high:.3f}]")
    successes, _, iteration = picks[across.models_dir]
    k = wins[len(runs) + runs.index(across)]
    low, high = wilson_interval(k, n)
    print(
        f"pick across the {len(runs)} seeds: seed {across.cfg.seed}, iteration {iteration} "
        f"({successes}/{cfg.val_episodes} on validation), {across.models_dir / f'model_{iteration}.pth'}\n"
        f"its test: {k}/{n}  Wilson 95% [{low:.3f}, {high:.3f}]"
    )


if __name__ == "__main__":
    guarded(main, (ValueError, KeyError, OSError, CheckpointError, DatasetError, TrainingError), PROG)
