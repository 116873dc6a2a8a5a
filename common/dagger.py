"""The DAgger loop (Ross, Gordon & Bagnell, 2011), shared by every task.

For i = 1..N: mix the expert and the current policy with weight beta_i, collect T steps,
label every visited state with the expert's action, aggregate D <- D u D_i, train the next
policy on D, save it as model_i.pth and score it on fixed validation episodes; the best one
is also saved as best.pth.

Seeds: test episodes use seeds below VALIDATION_SEED, validation episodes VALIDATION_SEED + k,
and collection episodes are drawn at or above COLLECTION_SEED, so the three never overlap.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from common.beta import beta_schedule
from common.checkpoint import CheckpointError
from common.cli import run_script, show_log
from common.collection import Collected, open_teacher
from common.dataset import AggregatedDataset, DatasetError
from common.env_pool import EnvPool
from common.human import WindowError, display_problem
from common.identity import identifying_settings
from common.plots import plot_learning_curve
from common.process import (
    OtherLoad,
    acting_threads,
    keep_heap,
    release_memory,
    run_threads,
    training_threads,
    tune_thread,
)
from common.rollout import resolve_device
from common.run_files import BEST_FILE, LEARNING_CURVE_FILE, RunFiles, RunLockedError
from common.settings import DaggerConfig
from common.task import Task
from common.train import cosine_lr, train_policy, trainable, validation_mask
from common.validation import BackgroundValidator, Trained, Validator

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

VALIDATION_SEED = 1_000_000

log = logging.getLogger(__name__)


def check_test_episodes(*episodes: int) -> None:
    """Test episodes are seeds 0..n-1: refuse an n that would reach the validation seeds."""
    if max(episodes) > VALIDATION_SEED:
        raise ValueError(f"test episodes must stay below the validation seeds, {VALIDATION_SEED}")


def iteration_seed(seed: int, iteration: int) -> int:
    """The torch seed of iteration `iteration` of the run with seed `seed`."""
    return seed * 1_000_003 + iteration


def run_dagger(task: Task, cfg: DaggerConfig, stop_after: int | None = None) -> list[dict[str, Any]]:
    """Run DAgger and return one metrics row per iteration done so far.

    Args:
        task: the task's builders.
        cfg: run settings; cfg.task_kwargs() builds the env, the expert and the policy.
        stop_after: return once this iteration is complete (default: cfg.iterations), leaving a run
            that `--resume` continues exactly as if it had not stopped; the learning curve and the
            closing line come when the last iteration is done.
    """
    last = cfg.iterations if stop_after is None else min(stop_after, cfg.iterations)
    schedule = beta_schedule(cfg.beta_schedule, cfg.beta_base, cfg.iterations)
    with DaggerRun(task, cfg) as run:
        for i in range(run.done + 1, last + 1):
            beta = schedule(i)
            rng, generator = iteration_streams(cfg.seed, i)
            collected = run.collect(i, beta, rng)
            if collected.stopped and not len(collected.images):  # a person quit before labelling anything
                run.save_validated(last=True)
                break
            fit = run.train(i, generator)
            run.validate(i, beta, collected, fit)
            run.save_validated(last=i == last or collected.stopped)
            if collected.stopped:
                break
        run.report()
    return run.rows


def iteration_streams(seed: int, iteration: int) -> tuple[np.random.Generator, torch.Generator]:
    """Iteration `iteration`'s random streams: collection's and the minibatches'; torch's global one reseeded.

    Every stream restarts from (seed, iteration), so that a resumed iteration repeats exactly.
    """
    torch.manual_seed(iteration_seed(seed, iteration))
    rng = np.random.default_rng([seed, iteration])
    return rng, torch.Generator().manual_seed(iteration_seed(seed, iteration))


class DaggerRun:
    """A DAgger run's parts, open from the start of the run to its end, and the iterations it saved.

    Opening it builds the env and the teacher before any file is written, so that bad settings
    leave nothing behind; then it opens the run's files, restores the iterations a resumed run
    completed, and starts the validator. Leaving it closes each part; after an error it first saves
    each iteration whose validation finished, as validating in the run's env would have saved it.

    Attributes:
        done: the iterations complete when the run opened.
        rows: one metrics row per complete iteration.
        best: the complete iteration with the best validation (0: none yet).
        stopped: a person ended the run (Esc) during the last collection.
    """

    def __init__(self, task: Task, cfg: DaggerConfig) -> None:
        self.task, self.cfg = task, cfg
        self.device, self.kwargs = resolve_device(cfg.device), cfg.task_kwargs()
        self.stopped, self.seconds, self.shard_digest, self.cpu_start = False, {}, "", 0.0
        with contextlib.ExitStack() as parts:
            self.env = task.make_env(**self.kwargs.env)
            parts.callback(self.env.close)
            self.teacher = open_teacher(task, cfg, self.kwargs, self.env, parts)
            self.files = RunFiles(task.name, cfg)
            self.done = self.files.open()
            parts.callback(self.files.close)
            if self.done and cfg.expert != "privileged":
                tqdm.write("its labels came from a person: the iterations to come depend on them, not on --seed alone")
            self.validator = self._open_validator(parts)
            self.board = _tensorboard(task, cfg, self.done) if cfg.tensorboard else None
            if self.board is not None:
                parts.callback(self.board.close)
            torch.manual_seed(cfg.seed)
            self.threads = parts.enter_context(run_threads(env_processes=cfg.num_envs > 0))
            self.load = OtherLoad()
            tune_thread()
            keep_heap()
            self.policy = task.make_policy(**self.kwargs.policy)
            self.optimizer = trainable(self.policy, self.device, cfg.lr, cfg.precision, cfg.channels_last)
            self.dataset = _dataset(task, self.files, self.env)
            self.rows, self.best = (
                self.files.restore(self.done, self.policy, self.optimizer, self.dataset) if self.done else ([], 0)
            )
            self._parts = parts.pop_all()

    def _open_validator(self, parts: contextlib.ExitStack) -> Validator:
        """What scores each trained policy on the validation seeds: env processes (--num-envs), else the run's env."""
        seeds = range(VALIDATION_SEED, VALIDATION_SEED + self.cfg.val_episodes)
        if self.cfg.num_envs > 0:
            pool = EnvPool(self.task, self.kwargs.env, self.cfg.num_envs)
            parts.callback(pool.close)
            validator: Validator = BackgroundValidator(pool, seeds, self.device)
        else:
            validator = Validator(self.env, self.task, seeds, self.device)
        parts.callback(validator.close)
        return validator

    def __enter__(self) -> DaggerRun:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: Any) -> None:
        with self._parts:  # closed whatever happens here
            if error is not None:
                self._save_each(self.validator.salvage())

    def collect(self, iteration: int, beta: float, rng: np.random.Generator) -> Collected:
        """Collect the iteration's labelled steps with the student and the expert mixed by `beta`; add them to D."""
        self.seconds, self.cpu_start = {}, time.process_time()
        with _phase(iteration, "collect", self.seconds), acting_threads():
            collected = self.teacher.collect(iteration, self.policy, self.device, beta, rng)
            self.stopped = collected.stopped
            if len(collected.images) or not collected.stopped:  # a shard per iteration, empty ones too
                self.shard_digest = self.dataset.aggregate(
                    iteration, collected.images, collected.labels, collected.story
                )
        return collected

    def train(self, iteration: int, generator: torch.Generator) -> dict[str, float]:
        """Train the policy on D: on from the last one, or anew with --retrain-epochs (the report's way)."""
        cfg = self.cfg
        steps = _train_steps(cfg, len(self.dataset))
        with _phase(iteration, "train", self.seconds), training_threads(self.load, self.threads) as threads:
            if cfg.retrain_epochs > 0:
                self.policy = self.task.make_policy(**self.kwargs.policy)
                self.optimizer = trainable(self.policy, self.device, cfg.lr, cfg.precision, cfg.channels_last)
            fit = train_policy(
                self.policy,
                self.optimizer,
                self.dataset,
                steps=steps,
                batch_size=cfg.batch_size,
                generator=generator,
                device=self.device,
                shift=cfg.augment_shift,
                precision=cfg.precision,
                lr_at=cosine_lr(cfg.lr, steps, cfg.lr_warmup) if cfg.lr_schedule == "cosine" else None,
                channels_last=cfg.channels_last,
                takeover_share=cfg.takeover_share,
            )
        return fit | {"threads": threads}

    def validate(self, iteration: int, beta: float, collected: Collected, fit: dict[str, float]) -> None:
        """Hand the trained policy to the validator, with the iteration's metrics so far."""
        row = _row(iteration, beta, collected, self.dataset, fit, self.seconds)
        if iteration % self.cfg.val_every == 0 or iteration == self.cfg.iterations:
            self.validator.submit(row, self.policy, self.optimizer, self.shard_digest)
        else:
            self.validator.pass_over(row, self.policy, self.optimizer, self.shard_digest)
        row["cpu_seconds"] = time.process_time() - self.cpu_start  # in the run's env, its validation too

    def save_validated(self, last: bool) -> None:
        """Save the iterations whose validation is due; `last`: all of them, as no more will come."""
        self._save_each(self.validator.ready(last=last))

    def _save_each(self, validated: Iterable[Trained]) -> None:
        """Complete each iteration's row with its validation, save it and report it, in order.

        One that does not follow the saved ones (after an error) and those after it are dropped.
        """
        for trained in validated:
            if trained.iteration != len(self.rows) + 1:
                break
            scores, seconds = trained.validation.result()
            row = trained.row | {
                "val_success_rate": scores["success_rate"],
                "val_mean_final_error": scores["mean_final_error"],
                "eval_seconds": seconds,
            }
            log.debug("iteration %d: save", row["iteration"])
            self.best = self.files.save_iteration(
                trained.state, trained.optimizer_state, self.kwargs, [*self.rows, row], self.best, trained.shard_digest
            )
            self.rows.append(row)  # only once saved: rows are the complete iterations
            if self.board is not None:
                _log_scalars(self.board, row)
            tqdm.write(format_row(row))
            release_memory()

    def report(self) -> None:
        """The closing line, and the learning curve once the last iteration is done."""
        rows, best = self.rows, self.best
        if self.stopped:
            tqdm.write(f"stopped after iteration {len(rows)}, as the person asked; --resume continues the run")
        elif rows and len(rows) == self.cfg.iterations:
            curve = self.files.models_dir / LEARNING_CURVE_FILE
            plot_learning_curve(rows, curve, title=f"DAgger on {self.task.name}")
            tqdm.write(
                f"done: {len(rows)} iterations; best is iteration {best} (validation success "
                f"{rows[best - 1]['val_success_rate']:.2f}), saved as {self.files.models_dir / BEST_FILE}"
            )


def _dataset(task: Task, files: RunFiles, env: gym.Env) -> AggregatedDataset:
    """The run's D, empty: its shards go to files.data_dir and carry the run's identity."""
    space = env.action_space
    shape = env.observation_space.shape
    return AggregatedDataset(files.data_dir, task.name, shape, space.shape[0], files.run_id, (space.low, space.high))


def _log_scalars(board: SummaryWriter, row: dict[str, Any]) -> None:
    """An iteration's metrics, to TensorBoard."""
    for key, value in row.items():
        if key != "iteration" and value is not None:  # an iteration --val-every passed over has no scores
            board.add_scalar(key, value, row["iteration"])
    board.flush()


def _row(
    iteration: int,
    beta: float,
    collected: Collected,
    dataset: AggregatedDataset,
    fit: dict[str, Any],
    seconds: dict[str, float],
) -> dict[str, Any]:
    """An iteration's metrics row, before its validation (and its cpu_seconds)."""
    return {
        "iteration": iteration,
        "beta": beta,
        "expert_share": collected.expert_share,
        "samples_added": len(collected.images),
        "env_steps": collected.env_steps,
        "takeovers": collected.takeovers,
        "help_requests": collected.requests,
        "help_requests_risky": collected.risky_requests,
        "expert_labels": len(collected.images),  # the expert's effort: what it labelled and what it drove
        "expert_steps": collected.counted["expert_steps"],
        **{f"samples_{phase}": n for phase, n in sorted(collected.counted["phases"].items())},
        "dataset_samples": len(dataset),
        "dataset_bytes": dataset.nbytes,
        "train_loss": fit["train_loss"],
        "val_loss": fit["val_loss"],
        "train_steps_taken": fit["steps"],
        "train_threads": fit["threads"],
        "val_success_rate": None,  # these two and eval_seconds come with the validation
        "val_mean_final_error": None,
        "collect_seconds": seconds["collect"],
        "train_seconds": seconds["train"],
        "eval_seconds": None,
        # This process's threads only (not --num-envs' env processes). Unlike the wall times it
        # leaves out the time other work held the core, though not the slowdown of sharing its
        # caches or its hyperthread sibling. With env processes it holds this iteration's
        # collection and training, and the part of the previous one's validation (its policy's
        # inference) that ran meanwhile.
        "cpu_seconds": None,
    }


@contextlib.contextmanager
def _phase(iteration: int, name: str, seconds: dict[str, float]) -> Iterator[None]:
    """Log the start of a phase of an iteration and add its duration to `seconds[name]`."""
    log.debug("iteration %d: %s", iteration, name)
    start = time.perf_counter()
    yield
    seconds[name] = time.perf_counter() - start


def run_name(task: Task, cfg: DaggerConfig) -> str:
    """The task and every setting away from its baseline (common/identity.py), e.g. franka_pick-beta_base=0.3-seed=1.

    Baselines, not today's defaults: the name of a run's folder stays its own when a default changes.
    """
    settings = identifying_settings(cfg)
    if cfg.demos:  # by content, as in the run's identity
        settings["demos"] = settings["demos"].split(":")[-1][:12]
    return "-".join([task.name, *(f"{k}={v}" for k, v in settings.items())])


def _tensorboard(task: Task, cfg: DaggerConfig, done: int) -> SummaryWriter:
    """A writer into cfg.tensorboard/<run_name>; a resumed run drops what a killed one logged past `done`."""
    from torch.utils.tensorboard import SummaryWriter  # imports TensorBoard: only when asked for

    return SummaryWriter(Path(cfg.tensorboard) / run_name(task, cfg), purge_step=done + 1)


def _train_steps(cfg: DaggerConfig, dataset_size: int) -> int:
    """Gradient steps of an iteration: whole epochs of D's training split to retrain, else --train-steps."""
    if cfg.retrain_epochs > 0:
        n_train = int((~validation_mask(dataset_size)).sum())
        return cfg.retrain_epochs * -(-n_train // cfg.batch_size)
    return cfg.train_steps


def dagger_main(task: Task, config: type[DaggerConfig], description: str, prog: str) -> None:
    """The whole training script of a task: parse its Config, run DAgger, report errors on one line.

    Args:
        task: the task.
        config: the task's DaggerConfig subclass.
        description: the script's --help line.
        prog: the script's name in messages.
    """

    def train(cfg: DaggerConfig) -> None:
        show_log(cfg.verbose, ("common", task.name))  # a task's package has its name
        problem = display_problem() if cfg.expert == "human" else None
        if problem:
            raise ValueError(problem)  # before anything is written
        run_dagger(task, cfg)

    errors = (DatasetError, CheckpointError, ValueError, OSError, RunLockedError, FloatingPointError, WindowError)
    run_script(config, description, prog, train, errors)


def format_row(row: dict[str, Any]) -> str:
    """One printed line per iteration."""
    return (
        f"iter {row['iteration']:3d} | beta {row['beta']:.3f} | expert {row['expert_share']:.2f} | "
        f"+{row['samples_added']} -> {row['dataset_samples']} samples, {row['dataset_bytes'] / 1e6:.2f} MB | "
        f"loss train {row['train_loss']:.4f} val {row['val_loss']:.4f} | "
        f"{_validation(row)} | s collect {row['collect_seconds']:.1f} train {row['train_seconds']:.1f}"
        + (f" eval {row['eval_seconds']:.1f}" if row["eval_seconds"] is not None else "")
    )


def _validation(row: dict[str, Any]) -> str:
    if row["val_success_rate"] is None:
        return "not validated (--val-every)"
    return f"val success {row['val_success_rate']:.2f} error {row['val_mean_final_error']:.2f}"
