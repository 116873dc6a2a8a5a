"""The DAgger loop (Ross, Gordon & Bagnell, 2011), shared by every task.

For i = 1..N: mix the expert and the current policy with weight beta_i, collect T steps,
label every visited state with the expert's action, aggregate D <- D u D_i, train the next
policy on D, save it as model_i.pth and score it on fixed validation episodes; the best one
is also saved as best.pth.

Seeds: test episodes use seeds below VALIDATION_SEED, validation episodes VALIDATION_SEED + k,
and collection episodes are drawn at or above COLLECTION_SEED, so the three never overlap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from common.beta import SCHEDULES, beta_schedule
from common.checkpoint import load_checkpoint, save_checkpoint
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
OPTIMIZER_FILE = "optimizer.pth"
# Settings a resumed run may change: they alter neither the data nor the weights.
RESUME_MAY_CHANGE = ("iterations", "resume", "overwrite", "progress", "device", "verbose")

log = logging.getLogger(__name__)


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
    augment_shift: int = arg(0, "translate each training image by up to this many pixels (0: off)")
    val_episodes: int = arg(50, "validation episodes scored after every iteration")
    image_size: int = arg(64, "side of the square observation image, pixels")
    seed: int = arg(0, "seed of collection, initialisation and minibatches")
    models_dir: str = arg("models/task", "where model_N.pth, best.pth, metrics and the learning curve go")
    data_dir: str = arg("data/task", "where the aggregated dataset's shards go")
    device: str = arg("auto", "torch device: auto (cuda when present), cpu, cuda")
    overwrite: bool = arg(False, "delete an existing run in models-dir and data-dir first")
    resume: bool = arg(False, "continue the run in models-dir and data-dir from its last complete iteration")
    verbose: bool = arg(False, "log the start of each phase of each iteration to stderr")
    progress: bool = arg(True, "show progress bars")

    def __post_init__(self) -> None:
        for name in ("iterations", "steps_per_iter", "batch_size", "val_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("train_steps", "retrain_epochs", "explore_noise", "augment_shift"):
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
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite exclude each other")

    def task_kwargs(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
        """The keyword arguments of task.make_env, task.make_expert and task.make_policy.

        They are stored in every checkpoint, so that replay rebuilds the same env and policy;
        each task's Config adds its own settings.
        """
        return {"image_size": self.image_size}, {}, {"image_size": self.image_size}


def _trim_heap() -> None:
    """Hand the memory freed during an iteration back to the OS (glibc only; a no-op elsewhere).

    glibc keeps freed heap memory for reuse, and the large short-lived buffers of an iteration
    (checkpoints, validation batches) fragment it, so the process grew several times faster than
    D. bench/path2d_memory.py prints peak RSS against dataset size.
    """
    libc = _libc()
    if libc is not None and hasattr(libc, "malloc_trim"):
        libc.malloc_trim(0)


@functools.cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")  # runs ldconfig: once per process
    return ctypes.CDLL(name) if name else None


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


class ResumeError(ValueError):
    """A run that cannot be resumed: nothing saved, or saved with other settings."""


def _start_fresh(cfg: DaggerConfig, models_dir: Path, data_dir: Path) -> None:
    """Check nothing would be overwritten (unless --overwrite), then clear the run's files."""
    existing = [p for p in (models_dir / MANIFEST_FILE, models_dir / METRICS_FILE) if p.exists()]
    existing += sorted(data_dir.glob(SHARD_GLOB))[:1] + sorted(models_dir.glob("model_*.pth"))[:1]
    if existing and not cfg.overwrite:
        raise FileExistsError(
            f"a run already exists ({existing[0]}); pass --resume to continue it, --overwrite to replace it, "
            "or choose other --models-dir/--data-dir"
        )
    for path in list(data_dir.glob(SHARD_GLOB)) + list(models_dir.glob("model_*.pth")):
        path.unlink()
    for name in (MANIFEST_FILE, METRICS_FILE, OPTIMIZER_FILE, "best.pth", "learning_curve.png"):
        (models_dir / name).unlink(missing_ok=True)


def _check_resumable(cfg: DaggerConfig, models_dir: Path) -> dict[str, Any]:
    """The saved manifest, once its config is shown to agree with `cfg`."""
    path = models_dir / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text())
        saved, done = manifest["config"], int(manifest["completed_iterations"])
    except FileNotFoundError:
        raise ResumeError(f"{path}: no run to resume (start one without --resume)") from None
    except (OSError, ValueError, KeyError, TypeError):
        raise ResumeError(f"{path}: unreadable run manifest") from None
    # A setting added after the run was saved is taken at its default, the value the run had.
    defaults = {f.name: f.default for f in fields(cfg)}
    for name, value in asdict(cfg).items():
        if name not in RESUME_MAY_CHANGE and saved.get(name, defaults[name]) != value:
            flag = "--" + name.replace("_", "-")
            raise ResumeError(
                f"cannot resume: {flag} is {value!r} but the saved run used {saved.get(name, defaults[name])!r}"
            )
    if cfg.beta_schedule == "linear" and saved.get("iterations") != cfg.iterations:
        raise ResumeError("cannot resume: a linear beta schedule depends on --iterations, which differs")
    if done > cfg.iterations:
        raise ResumeError(f"cannot resume: the saved run completed {done} iterations, more than --iterations")
    return manifest


def _write_manifest(models_dir: Path, task: Task, config: dict[str, Any], done: int, best: int) -> None:
    manifest = {"task": task.name, "config": config, "completed_iterations": done, "best_iteration": best}
    atomic_write_bytes(models_dir / MANIFEST_FILE, json.dumps(manifest, indent=2).encode())


def _score(row: dict[str, Any]) -> tuple[float, float]:
    """Validation success first, then lower mean final error."""
    return row["val_success_rate"], -row["val_mean_final_error"]


def run_dagger(task: Task, cfg: DaggerConfig) -> list[dict[str, Any]]:
    """Run DAgger and return one metrics row per iteration.

    Args:
        task: the task's builders.
        cfg: run settings; cfg.task_kwargs() builds the env, the expert and the policy.
    """
    if cfg.verbose:
        logging.basicConfig(stream=sys.stderr, level=logging.DEBUG, format="%(message)s")
    device = resolve_device(cfg.device)
    env_kwargs, expert_kwargs, policy_kwargs = cfg.task_kwargs()
    models_dir, data_dir = Path(cfg.models_dir), Path(cfg.data_dir)
    config = asdict(cfg)
    manifest = _check_resumable(cfg, models_dir) if cfg.resume else None
    if manifest is None:
        _start_fresh(cfg, models_dir, data_dir)
        models_dir.mkdir(parents=True, exist_ok=True)
        data_dir.mkdir(parents=True, exist_ok=True)
        _write_manifest(models_dir, task, config, 0, 0)
    done = manifest["completed_iterations"] if manifest else 0
    for stale in list(models_dir.glob(".*.tmp")) + list(data_dir.glob(".*.tmp")):
        stale.unlink()  # temporaries of writes that a killed run never finished

    torch.manual_seed(cfg.seed)
    torch.set_flush_denormal(True)  # denormal activations early in training slow CPU kernels several-fold
    schedule = beta_schedule(cfg.beta_schedule, cfg.beta_base, cfg.iterations)
    env = task.make_env(**env_kwargs)
    expert = task.make_expert(env, **expert_kwargs)
    policy = task.make_policy(**policy_kwargs).to(device)
    optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    dataset = AggregatedDataset(data_dir, task.name, env.observation_space.shape, env.action_space.shape[0])
    rows: list[dict[str, Any]] = []
    if done:
        dataset.load(done)
        policy.load_state_dict(load_checkpoint(models_dir / f"model_{done}.pth", task.name)["state_dict"])
        optimizer.load_state_dict(load_checkpoint(models_dir / OPTIMIZER_FILE, task.name)["optimizer"])
        rows = [json.loads(line) for line in (models_dir / METRICS_FILE).read_text().splitlines()[:done]]
        best_iteration = max(rows, key=_score)["iteration"]
        # A run killed between writing best.pth and its manifest left the best of an unfinished iteration.
        atomic_write_bytes(models_dir / "best.pth", (models_dir / f"model_{best_iteration}.pth").read_bytes())
        tqdm.write(f"resuming after iteration {done} with {len(dataset)} samples")
    else:
        best_iteration = 0
    val_seeds = range(VALIDATION_SEED, VALIDATION_SEED + cfg.val_episodes)
    for i in range(done + 1, cfg.iterations + 1):
        # Every random stream restarts from (seed, i), so a resumed iteration repeats exactly.
        rng = np.random.default_rng([cfg.seed, i])
        torch.manual_seed(cfg.seed * 1_000_003 + i)
        generator = torch.Generator().manual_seed(cfg.seed * 1_000_003 + i)
        beta = schedule(i)
        log.debug("iteration %d: collect", i)
        t0 = time.perf_counter()
        images, labels, share = collect(
            env, expert, policy_actor(policy, device), beta, cfg.mixing, cfg.steps_per_iter, rng, cfg.explore_noise
        )
        dataset.aggregate(i, images, labels)
        t1 = time.perf_counter()

        log.debug("iteration %d: train", i)
        if cfg.retrain_epochs > 0:
            policy = task.make_policy(**policy_kwargs).to(device)
            optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
            n_train = int((~validation_mask(len(dataset))).sum())
            steps = cfg.retrain_epochs * -(-n_train // cfg.batch_size)
        else:
            steps = cfg.train_steps
        fit = train_policy(
            policy, optimizer, dataset, steps, cfg.batch_size, generator, device, cfg.progress, cfg.augment_shift
        )
        t2 = time.perf_counter()

        log.debug("iteration %d: evaluate", i)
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
        # Everything of iteration i is on disk before the manifest says it is complete.
        log.debug("iteration %d: save", i)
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
        if not best_iteration or _score(row) > _score(rows[best_iteration - 1]):
            best_iteration = i
            atomic_write_bytes(models_dir / "best.pth", data)
        save_checkpoint(models_dir / OPTIMIZER_FILE, task=task.name, iteration=i, optimizer=optimizer.state_dict())
        atomic_write_bytes(models_dir / METRICS_FILE, "".join(json.dumps(r) + "\n" for r in rows).encode())
        _write_manifest(models_dir, task, config, i, best_iteration)
        tqdm.write(format_row(row))
        _trim_heap()
    env.close()
    if rows:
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
