"""The DAgger loop (Ross, Gordon & Bagnell, 2011), shared by every task.

For i = 1..N: mix the expert and the current policy with weight beta_i, collect T steps,
label every visited state with the expert's action, aggregate D <- D u D_i, train the next
policy on D, save it as model_i.pth and score it on fixed validation episodes; the best one
is also saved as best.pth.

Seeds: test episodes use seeds below VALIDATION_SEED, validation episodes VALIDATION_SEED + k,
and collection episodes are drawn at or above COLLECTION_SEED, so the three never overlap.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from common.beta import SCHEDULES, beta_schedule
from common.checkpoint import save_checkpoint
from common.cli import arg
from common.dataset import SHARD_GLOB, AggregatedDataset
from common.fileio import atomic_write_bytes
from common.plots import plot_learning_curve
from common.rollout import evaluate, policy_actor, resolve_device, summarize
from common.task import Expert, Task
from common.train import train_policy, validation_mask

VALIDATION_SEED = 1_000_000
COLLECTION_SEED = 10_000_000
MIXING_MODES = ("blend", "switch")
METRICS_FILE = "metrics.jsonl"
MANIFEST_FILE = "run.json"


@dataclass
class DaggerConfig:
    """Settings of a DAgger run that every task shares; each task's script extends it."""

    iterations: int = arg(18, "DAgger iterations N")
    steps_per_iter: int = arg(100, "environment steps T collected per iteration")
    beta_schedule: str = arg("exponential", "beta_i schedule", choices=SCHEDULES)
    beta_base: float = arg(0.9, "b: beta_i = b^(i-1) (exponential), b (constant), 1 -> b (linear)")
    mixing: str = arg(
        "blend", "blend: a = beta a* + (1-beta) a_hat; switch: the expert acts with probability beta",
        choices=MIXING_MODES,
    )
    lr: float = arg(1e-4, "Adam learning rate")
    train_steps: int = arg(600, "gradient steps per iteration, warm-starting from the previous policy")
    retrain_epochs: int = arg(0, "if > 0: retrain from scratch, this many epochs per iteration (the report's way)")
    explore_noise: float = arg(0.0, "std of Gaussian noise added to the executed action, as a fraction of its bound")
    batch_size: int = arg(64, "minibatch size")
    val_episodes: int = arg(50, "validation episodes scored after every iteration")
    image_size: int = arg(64, "side of the square observation image, pixels")
    seed: int = arg(0, "seed of collection, initialisation and minibatches")
    models_dir: str = arg("models/task", "where model_N.pth, best.pth, metrics and the learning curve go")
    data_dir: str = arg("data/task", "where the aggregated dataset's shards go")
    device: str = arg("auto", "torch device: auto (cuda when present), cpu, cuda")
    overwrite: bool = arg(False, "delete an existing run in models-dir and data-dir first")
    progress: bool = arg(True, "show progress bars")

    def __post_init__(self) -> None:
        for name in ("iterations", "steps_per_iter", "batch_size", "val_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("train_steps", "retrain_epochs", "explore_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        if self.retrain_epochs == 0 and self.train_steps == 0:
            raise ValueError("--train-steps must be >= 1 unless --retrain-epochs is set")
        if not (self.lr > 0 and np.isfinite(self.lr)):
            raise ValueError(f"--lr must be a positive number, got {self.lr}")
        if self.mixing not in MIXING_MODES:
            raise ValueError(f"--mixing must be one of {', '.join(MIXING_MODES)}, got {self.mixing!r}")
        if self.device not in ("auto", "cpu") and not self.device.startswith("cuda"):
            raise ValueError(f"--device must be auto, cpu or cuda[:N], got {self.device!r}")
        beta_schedule(self.beta_schedule, self.beta_base, self.iterations)  # validates both


def collect(
    env, expert: Expert, act, beta: float, mixing: str, steps: int, rng: np.random.Generator, noise: float = 0.0
):
    """Sample `steps` steps with pi_i = beta pi* + (1 - beta) pi_hat, restarting episodes as they end.

    Whoever acts, each stored label is the expert's action on the stored image's state.
    `noise` > 0 perturbs the executed action (never the label) with Gaussian noise of that
    standard deviation, relative to the action bound, so that D also holds the states off the
    expert's path from which it recovers (as in DART, Laskey et al. 2017).

    Returns:
        (images, expert actions, expert share): the share is the fraction of steps the expert
        acted (switch) or its weight in the blended action (blend).
    """
    images, labels, share = [], [], 0.0
    obs, info = env.reset(seed=int(rng.integers(COLLECTION_SEED, 2**31 - 1)))
    for _ in range(steps):
        a_star = expert(info)
        images.append(obs)
        labels.append(a_star)
        if beta >= 1.0:
            action, w = a_star, 1.0
        elif mixing == "switch":
            w = float(rng.random() < beta)
            action = a_star if w else act(obs, info)
        else:
            action, w = beta * a_star + (1.0 - beta) * act(obs, info), beta
        share += w
        if noise > 0:
            action = action + rng.normal(0.0, noise, size=action.shape) * env.action_space.high
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset(seed=int(rng.integers(COLLECTION_SEED, 2**31 - 1)))
    return np.stack(images), np.stack(labels).astype(np.float32), share / steps


def _prepare_dirs(cfg: DaggerConfig) -> tuple[Path, Path]:
    models_dir, data_dir = Path(cfg.models_dir), Path(cfg.data_dir)
    existing = [p for p in (models_dir / MANIFEST_FILE, models_dir / METRICS_FILE) if p.exists()]
    existing += sorted(data_dir.glob(SHARD_GLOB))[:1] + sorted(models_dir.glob("model_*.pth"))[:1]
    if existing and not cfg.overwrite:
        raise FileExistsError(
            f"a run already exists ({existing[0]}); pass --overwrite to replace it, "
            "or choose other --models-dir/--data-dir"
        )
    for path in list(data_dir.glob(SHARD_GLOB)) + list(models_dir.glob("model_*.pth")):
        path.unlink()
    for name in (MANIFEST_FILE, METRICS_FILE, "best.pth", "learning_curve.png"):
        (models_dir / name).unlink(missing_ok=True)
    models_dir.mkdir(parents=True, exist_ok=True)
    data_dir.mkdir(parents=True, exist_ok=True)
    return models_dir, data_dir


def run_dagger(
    task: Task,
    cfg: DaggerConfig,
    env_kwargs: dict[str, Any],
    expert_kwargs: dict[str, Any],
    policy_kwargs: dict[str, Any],
) -> list[dict[str, Any]]:
    """Run DAgger and return one metrics row per iteration.

    Args:
        task: the task's builders.
        cfg: run settings.
        env_kwargs: for task.make_env; stored in each checkpoint.
        expert_kwargs: for task.make_expert; stored in each checkpoint.
        policy_kwargs: for task.make_policy; stored in each checkpoint.
    """
    device = resolve_device(cfg.device)
    models_dir, data_dir = _prepare_dirs(cfg)
    torch.manual_seed(cfg.seed)
    torch.set_flush_denormal(True)  # denormal activations early in training slow CPU kernels several-fold
    schedule = beta_schedule(cfg.beta_schedule, cfg.beta_base, cfg.iterations)
    env = task.make_env(**env_kwargs)
    expert = task.make_expert(env, **expert_kwargs)
    policy = task.make_policy(**policy_kwargs).to(device)
    optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    dataset = AggregatedDataset(data_dir, task.name, env.observation_space.shape, env.action_space.shape[0])
    val_seeds = range(VALIDATION_SEED, VALIDATION_SEED + cfg.val_episodes)
    config = asdict(cfg)
    rows: list[dict[str, Any]] = []
    best: tuple[float, float] | None = None
    best_iteration = 0
    for i in range(1, cfg.iterations + 1):
        rng = np.random.default_rng([cfg.seed, i])
        beta = schedule(i)
        t0 = time.perf_counter()
        images, labels, share = collect(
            env, expert, policy_actor(policy, device), beta, cfg.mixing, cfg.steps_per_iter, rng, cfg.explore_noise
        )
        dataset.aggregate(i, images, labels)
        t1 = time.perf_counter()

        generator = torch.Generator().manual_seed(cfg.seed * 1_000_003 + i)
        all_images, all_labels = dataset.arrays()
        if cfg.retrain_epochs > 0:
            policy = task.make_policy(**policy_kwargs).to(device)
            optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
            n_train = int((~validation_mask(len(all_images))).sum())
            steps = cfg.retrain_epochs * -(-n_train // cfg.batch_size)
        else:
            steps = cfg.train_steps
        fit = train_policy(
            policy, optimizer, all_images, all_labels, steps, cfg.batch_size, generator, device, cfg.progress
        )
        t2 = time.perf_counter()

        scores = summarize(evaluate(env, task, policy_actor(policy, device), val_seeds))
        t3 = time.perf_counter()
        row = {
            "iteration": i,
            "beta": beta,
            "expert_share": share,
            "samples_added": len(images),
            "dataset_samples": len(dataset),
            "dataset_bytes": dataset.nbytes,
            "train_loss": fit["train_loss"],
            "val_loss": fit["val_loss"],
            "val_success_rate": scores["success_rate"],
            "val_mean_final_error": scores["mean_final_error"],
            "collect_seconds": t1 - t0,
            "train_seconds": t2 - t1,
            "eval_seconds": t3 - t2,
        }
        rows.append(row)
        state = {k: v.detach().cpu() for k, v in policy.state_dict().items()}
        data = save_checkpoint(
            models_dir / f"model_{i}.pth",
            task=task.name,
            env=env_kwargs,
            expert=expert_kwargs,
            policy=policy_kwargs,
            state_dict=state,
            config=config,
            iteration=i,
            metrics=row,
        )
        score = (scores["success_rate"], -scores["mean_final_error"])
        if best is None or score > best:
            best, best_iteration = score, i
            atomic_write_bytes(models_dir / "best.pth", data)
        atomic_write_bytes(models_dir / METRICS_FILE, "".join(json.dumps(r) + "\n" for r in rows).encode())
        manifest = {"task": task.name, "config": config, "completed_iterations": i, "best_iteration": best_iteration}
        atomic_write_bytes(models_dir / MANIFEST_FILE, json.dumps(manifest, indent=2).encode())
        tqdm.write(format_row(row))
    env.close()
    plot_learning_curve(rows, models_dir / "learning_curve.png", title=f"DAgger on {task.name}")
    best_row = rows[best_iteration - 1]
    tqdm.write(f"done: {len(rows)} iterations; best is iteration {best_iteration} (validation success "
               f"{best_row['val_success_rate']:.2f}), saved as {models_dir / 'best.pth'}")
    return rows


def format_row(row: dict[str, Any]) -> str:
    """One printed line per iteration."""
    return (
        f"iter {row['iteration']:3d} | beta {row['beta']:.3f} | expert {row['expert_share']:.2f} | "
        f"+{row['samples_added']} -> {row['dataset_samples']} samples, {row['dataset_bytes'] / 1e6:.2f} MB | "
        f"loss train {row['train_loss']:.4f} val {row['val_loss']:.4f} | "
        f"val success {row['val_success_rate']:.2f} error {row['val_mean_final_error']:.2f} | "
        f"s collect {row['collect_seconds']:.1f} train {row['train_seconds']:.1f} eval {row['eval_seconds']:.1f}"
    )
