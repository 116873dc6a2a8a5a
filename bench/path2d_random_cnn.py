"""Does a path2d CNN learn the rule or the worlds? Same expert data, two architectures, new worlds.

    python -m bench.path2d_random_cnn                     # 20,000 samples, 3000 steps per CNN
    python -m bench.path2d_random_cnn --samples 5000 --steps 500

Expert (beta = 1) data from random worlds trains each CNN from the same seed with the same
budget. Each is then scored three ways: the MSE on every 10th sample of its own data (held out
from training, but from the worlds it trained on), the MSE on expert states of worlds it has
never seen, and closed-loop success on the first validation worlds (seeds 1,000,000 + k).
Always answering zero scores the mean squared label, printed first.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import tempfile
import time
from dataclasses import dataclass

import numpy as np
import torch

from common.cli import arg, check_minimum, guarded, parse_config
from common.dagger import VALIDATION_SEED, collect
from common.dataset import AggregatedDataset
from common.rollout import evaluate, policy_actor
from common.train import mse, train_policy
from path2d.env import Path2DEnv
from path2d.model import build_policy
from path2d.task import TASK

PROG = "python -m bench.path2d_random_cnn"
ARCHITECTURES = {"ImagePolicy (batch norm)": {"batch_norm": True}, "FieldPolicy": {"field": True}}


@dataclass
class Config:
    """Generalisation of the path2d CNNs to unseen random worlds."""

    samples: int = arg(20000, "expert samples to train on (about 50 per world)")
    test_samples: int = arg(2000, "expert samples from other worlds, for the unseen-world MSE")
    steps: int = arg(3000, "Adam steps per CNN")
    lr: float = arg(1e-3, "Adam learning rate")
    batch_size: int = arg(64, "minibatch size")
    episodes: int = arg(50, "closed-loop validation worlds per CNN")
    seed: int = arg(0, "seed of the data, the weights and the minibatches")

    def __post_init__(self) -> None:
        check_minimum(self, 1, "test_samples", "steps", "batch_size", "episodes")
        if self.samples < 2:
            raise ValueError(f"--samples must be >= 2 (sample 0 is held out), got {self.samples}")


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    torch.set_flush_denormal(True)
    device = torch.device("cpu")
    env = Path2DEnv(layout_mode="random")
    expert = TASK.make_expert(env)
    images, labels = collect(
        env, expert, None, beta=1.0, mixing="blend", steps=cfg.samples, rng=np.random.default_rng([cfg.seed, 1])
    )[:2]
    new_images, new_labels = collect(
        env, expert, None, beta=1.0, mixing="blend", steps=cfg.test_samples, rng=np.random.default_rng([cfg.seed, 2])
    )[:2]
    print(
        f"{cfg.samples} training and {cfg.test_samples} unseen-world expert samples; "
        f"answering zero scores MSE {float((new_labels**2).mean()):.3f}"
    )
    print(f"{'CNN':<26} {'held-out MSE':>12} {'unseen MSE':>11} {'success':>9} {'seconds':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        shape, width = env.observation_space.shape, env.action_space.shape[0]
        for part in ("train", "unseen"):
            (Path(tmp) / part).mkdir()
        dataset = AggregatedDataset(Path(tmp) / "train", TASK.name, shape, width)
        dataset.aggregate(1, images, labels)
        unseen_set = AggregatedDataset(Path(tmp) / "unseen", TASK.name, shape, width)
        unseen_set.aggregate(1, new_images, new_labels)
        for name, kwargs in ARCHITECTURES.items():
            start = time.perf_counter()
            torch.manual_seed(cfg.seed)
            policy = build_policy(**kwargs)
            optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
            fit = train_policy(
                policy,
                optimizer,
                dataset,
                cfg.steps,
                cfg.batch_size,
                torch.Generator().manual_seed(cfg.seed),
                device,
                progress=False,
            )
            unseen = mse(policy, unseen_set, np.arange(len(unseen_set)), device)
            seeds = range(VALIDATION_SEED, VALIDATION_SEED + cfg.episodes)
            successes = sum(e.success for e in evaluate(env, TASK, policy_actor(policy, device), seeds))
            print(
                f"{name:<26} {fit['val_loss']:>12.3f} {unseen:>11.3f} "
                f"{successes:>4}/{cfg.episodes:<4} {time.perf_counter() - start:>8.0f}"
            )
    env.close()


if __name__ == "__main__":
    guarded(main, (ValueError,), PROG)
