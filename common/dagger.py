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
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from common.beta import SCHEDULES, beta_schedule
from common.checkpoint import CheckpointError
from common.cli import SEED_LIMIT, arg, check_choices, check_finite, check_range, run_script, show_log
from common.collection import CollectionSettings, Gate, NoGate, StopCollection
from common.dataset import AggregatedDataset, DatasetError, load_shard
from common.env_pool import EnvPool
from common.fileio import check_folder_writable
from common.human import PersonGate, ScriptedPerson, TeachingWindow, WindowError, display_problem, open_window
from common.image import MAX_IMAGE_SIZE, MIN_IMAGE_SIZE
from common.plots import plot_learning_curve
from common.process import acting_threads, keep_heap, release_memory, run_threads, tune_thread
from common.rollout import Actor, check_device, policy_actor, resolve_device
from common.run_files import (
    BEST_FILE,
    LEARNING_CURVE_FILE,
    RunFiles,
    RunLockedError,
    identifying_settings,
)
from common.task import Expert, Task, TaskKwargs
from common.train import MIN_FIRST_SAMPLES, PRECISIONS, train_policy, trainable, validation_mask
from common.validation import BackgroundValidator, Trained, Validator

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

VALIDATION_SEED = 1_000_000
COLLECTION_SEED = 10_000_000

log = logging.getLogger(__name__)


@dataclass
class DaggerConfig(CollectionSettings):
    """Settings of a DAgger run that every task shares; each task's script extends it.

    The collection schemes' settings come from CollectionSettings (common/collection.py).
    """

    iterations: int = arg(18, "DAgger iterations N")
    steps_per_iter: int = arg(
        100, "labelled steps T stored per iteration (every step played, unless a gate skips some)"
    )
    beta_schedule: str = arg("exponential", "beta_i schedule", choices=SCHEDULES)
    beta_base: float = arg(0.9, "b: beta_i = b^(i-1) (exponential), b (constant), 1 -> b (linear)")
    lr: float = arg(1e-4, "Adam learning rate")
    train_steps: int = arg(600, "gradient steps per iteration, warm-starting from the previous policy")
    retrain_epochs: int = arg(0, "if > 0: retrain from scratch, this many epochs per iteration (the report's way)")
    batch_size: int = arg(64, "minibatch size")
    precision: str = arg(
        "fp32",
        "fp32, or bf16: training passes in bfloat16 autocast, channels-last, fused Adam (fast where the CPU "
        "has bfloat16 instructions, slower where it has not; see common/train.py)",
        choices=PRECISIONS,
    )
    augment_shift: int = arg(0, "translate each training image by up to this many pixels (0: off)")
    val_episodes: int = arg(50, "validation episodes scored after every iteration")
    image_size: int = arg(64, "side of the square observation image, pixels")
    seed: int = arg(0, "seed of collection, initialisation and minibatches")
    models_dir: str = arg("models/task", "where model_N.pth, best.pth, metrics and the learning curve go")
    data_dir: str = arg("data/task", "where the aggregated dataset's shards go")
    device: str = arg("auto", "torch device: auto (cuda when present), cpu, cuda")
    tensorboard: str = arg(
        "",
        "also log every iteration's metrics to TensorBoard in DIR, one sub-folder per run (metrics.jsonl stays)",
    )
    num_envs: int = arg(
        0,
        "play the validation episodes in this many env processes while the next iteration collects and trains, "
        "with one torch thread unless OMP_NUM_THREADS says otherwise; 0: in the run's env, before the next "
        "iteration (see common/env_pool.py)",
    )
    overwrite: bool = arg(False, "delete an existing run in models-dir and data-dir first")
    resume: bool = arg(False, "continue the run in models-dir and data-dir from its last complete iteration")
    verbose: bool = arg(False, "log the start of each phase of each iteration to stderr")

    def __post_init__(self) -> None:
        check_finite(self)
        check_choices(self)
        self.check_collection()
        check_range(self, 1, 100_000, "iterations", "val_episodes")
        check_range(self, MIN_FIRST_SAMPLES, 100_000, "steps_per_iter")
        check_range(self, 0, 64, "num_envs")
        check_range(self, 1, 4096, "batch_size")
        check_range(self, 0, 10_000_000, "train_steps", "retrain_epochs")
        check_range(self, 0, 8, "augment_shift")
        check_range(self, MIN_IMAGE_SIZE, MAX_IMAGE_SIZE, "image_size")
        check_range(self, 0, SEED_LIMIT - 1, "seed")
        if self.retrain_epochs == 0 and self.train_steps == 0:
            raise ValueError("--train-steps must be >= 1 unless --retrain-epochs is set")
        if not 0 < self.lr <= 1:
            raise ValueError(f"--lr must be in (0, 1], got {self.lr}")
        check_device(self.device)
        beta_schedule(self.beta_schedule, self.beta_base, self.iterations)  # validates both
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite exclude each other")
        if self.tensorboard:
            check_folder_writable(self.tensorboard, "--tensorboard")

    def ineffective_settings(self) -> dict[str, str]:
        """The settings that change nothing under the others, and why: the command line must not set them.

        Each would still give the run a new identity for the same samples and weights.
        """
        ineffective = {}
        if not self.gate_threshold:
            ineffective["gate_hold"] = "has no effect without a gate (--gate-threshold)"
        if not self.rollin_steps:
            ineffective["rollin_labels"] = "has no effect without a roll-in (--rollin-steps)"
        if self.beta_base == 1:  # beta is 1 at every iteration, under every schedule: the expert always acts
            never = "has no effect when beta is 1 at every iteration (--beta-base 1): the expert always acts"
            # A gate turned off (0) is what behaviour cloning means on a task whose default has one.
            gate = ("gate_threshold", "gate_hold") if self.gate_threshold else ()
            for name in ("mixing", *gate, *(("rollin_steps",) if self.rollin_labels else ())):
                ineffective.setdefault(name, never)
        return ineffective

    def task_kwargs(self) -> TaskKwargs:
        """The keyword arguments of task.make_env, task.make_expert and task.make_policy.

        They are stored in every checkpoint, so that replay rebuilds the same env and policy;
        each task's Config adds its own settings.
        """
        return TaskKwargs(env={"image_size": self.image_size}, expert={}, policy={"image_size": self.image_size})


def check_test_episodes(*episodes: int) -> None:
    """Test episodes are seeds 0..n-1: refuse an n that would reach the validation seeds."""
    if max(episodes) > VALIDATION_SEED:
        raise ValueError(f"test episodes must stay below the validation seeds, {VALIDATION_SEED}")


def iteration_seed(seed: int, iteration: int) -> int:
    """The torch seed of iteration `iteration` of the run with seed `seed`."""
    return seed * 1_000_003 + iteration


class Collected(NamedTuple):
    """What one iteration's collection stored, and how it went."""

    images: np.ndarray  # (n, C, H, W) uint8
    labels: np.ndarray  # (n, A) float32: the expert's action on each image's state
    expert_share: float  # over the env steps: the expert's weight in the executed action, 1 while it took over
    env_steps: int  # steps played: n plus any unlabelled ones
    takeovers: int  # times the gate handed the expert the controls (Turn.takes_over; a roll-in counts once)
    phases: dict[str, int]  # stored samples per expert phase, for an expert with phase(info); else empty
    stopped: bool  # the gate ended the collection before `steps` labels (StopCollection)


def collect(
    env: gym.Env,
    expert: Expert,
    act: Actor | None,
    *,
    beta: float,
    mixing: str,
    steps: int,
    rng: np.random.Generator,
    noise: float = 0.0,
    gate: Gate | None = None,
) -> Collected:
    """Store `steps` labelled steps of pi_i = beta pi* + (1 - beta) pi_hat, restarting episodes as they end.

    Whoever acts, each stored label is the expert's action on the stored image's state.

    Args:
        env: the task's env.
        expert: labels every state, and acts with weight (blend) or probability (switch) beta.
        act: the current policy; never called when beta >= 1 (so None will do there).
        beta: the expert's weight.
        mixing: "blend" or "switch".
        steps: how many labelled steps to store.
        rng: draws episode seeds, the switch coin and the noise.
        noise: if > 0, the executed action (never the label) is perturbed by Gaussian noise of
            this standard deviation relative to the action bound, so that D also holds the states
            off the expert's path from which it recovers (as in DART, Laskey et al. 2017).
        gate: decides at each step whether the expert takes over from the mixture and whether
            the step is labelled (common/collection.py); default: never, and always.
    """
    gate = gate or NoGate()
    phase_of = getattr(expert, "phase", None)
    images, labels, phases = [], [], Counter()
    share, played, takeovers = 0.0, 0, 0

    def reset() -> tuple[np.ndarray, dict[str, Any]]:
        seed = int(rng.integers(COLLECTION_SEED, 2**31 - 1))
        gate.reset(seed)
        return env.reset(seed=seed)

    obs, info = reset()
    stopped = False
    while len(images) < steps:
        a_star = expert(info)
        action, w = _mixture(a_star, act, obs, info, beta=beta, mixing=mixing, rng=rng)
        try:
            turn = gate(action, a_star)
        except StopCollection:
            stopped = True
            break
        if turn.expert_acts:
            action, w = a_star, 1.0
        takeovers += turn.takes_over
        if turn.labelled:
            images.append(obs)
            labels.append(a_star)
            if phase_of is not None:
                phases[phase_of(info).value] += 1
        share += w
        played += 1
        if noise > 0:
            action = action + rng.normal(0.0, noise, size=action.shape) * env.action_space.high
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = reset()
    shape, width = env.observation_space.shape, env.action_space.shape
    return Collected(
        np.stack(images) if images else np.empty((0, *shape), np.uint8),
        np.stack(labels).astype(np.float32) if labels else np.empty((0, *width), np.float32),
        share / max(played, 1),
        played,
        takeovers,
        dict(phases),
        stopped,
    )


def _mixture(
    a_star: np.ndarray,
    act: Actor | None,
    obs: np.ndarray,
    info: dict[str, Any],
    *,
    beta: float,
    mixing: str,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """pi_i's action at a state where the expert would take `a_star`, and the expert's weight in it."""
    if beta >= 1.0:
        return a_star, 1.0
    if mixing == "switch":
        w = float(rng.random() < beta)
        return (a_star if w else act(obs, info)), w
    return beta * a_star + (1.0 - beta) * act(obs, info), beta


def run_dagger(task: Task, cfg: DaggerConfig, stop_after: int | None = None) -> list[dict[str, Any]]:
    """Run DAgger and return one metrics row per iteration done so far.

    Args:
        task: the task's builders.
        cfg: run settings; cfg.task_kwargs() builds the env, the expert and the policy.
        stop_after: return once this iteration is complete (default: cfg.iterations), leaving a run
            that `--resume` continues exactly as if it had not stopped; the learning curve and the
            closing line come when the last iteration is done.
    """
    device, kwargs = resolve_device(cfg.device), cfg.task_kwargs()
    last = cfg.iterations if stop_after is None else min(stop_after, cfg.iterations)
    with contextlib.ExitStack() as run:
        # The env is built before any file is written, so that bad env settings leave nothing behind.
        env, teacher, files, done, validator, board = _open_run(task, cfg, kwargs, device, run)
        torch.manual_seed(cfg.seed)
        run.enter_context(run_threads(env_processes=cfg.num_envs > 0))
        tune_thread()
        keep_heap()
        schedule = beta_schedule(cfg.beta_schedule, cfg.beta_base, cfg.iterations)
        policy = task.make_policy(**kwargs.policy)
        optimizer = trainable(policy, device, cfg.lr, cfg.precision)
        dataset = _dataset(task, files, env)
        rows, best = files.restore(done, policy, optimizer, dataset) if done else ([], 0)
        stopped = False
        try:
            for i in range(done + 1, last + 1):
                # Every random stream restarts from (seed, i), so a resumed iteration repeats exactly.
                rng = np.random.default_rng([cfg.seed, i])
                torch.manual_seed(iteration_seed(cfg.seed, i))
                generator = torch.Generator().manual_seed(iteration_seed(cfg.seed, i))
                beta, seconds, cpu_start = schedule(i), {}, time.process_time()
                with _phase(i, "collect", seconds), acting_threads():
                    collected = teacher.collect(i, policy_actor(policy, device), beta, rng)
                    stopped = collected.stopped
                    if not len(collected.images):  # a person quit before labelling anything in it
                        for trained in validator.ready(last=True):
                            best = _save(trained, files, kwargs, rows, best, board)
                        break
                    shard_digest = dataset.aggregate(i, collected.images, collected.labels)
                with _phase(i, "train", seconds):
                    if cfg.retrain_epochs > 0:  # the report's way: a new policy every iteration
                        policy = task.make_policy(**kwargs.policy)
                        optimizer = trainable(policy, device, cfg.lr, cfg.precision)
                    fit = _train(cfg, policy, optimizer, dataset, generator, device)
                row = _row(i, beta, collected, dataset, fit, seconds)
                validator.submit(row, policy, optimizer, shard_digest)
                row["cpu_seconds"] = time.process_time() - cpu_start  # in the run's env, its validation too
                for trained in validator.ready(last=i == last or stopped):
                    best = _save(trained, files, kwargs, rows, best, board)
                if stopped:
                    break
        except BaseException:
            # Keep each iteration whose validation finished, as validating in the run's env would have
            # saved it before the next began; only after the iterations before it are saved.
            for trained in validator.salvage():
                if len(rows) != trained.iteration - 1:
                    break
                best = _save(trained, files, kwargs, rows, best, board)
            raise
        _close(task, cfg, files, rows, best, stopped)
    return rows


def _dataset(task: Task, files: RunFiles, env: gym.Env) -> AggregatedDataset:
    """The run's D, empty: its shards go to files.data_dir and carry the run's identity."""
    space = env.action_space
    shape = env.observation_space.shape
    return AggregatedDataset(files.data_dir, task.name, shape, space.shape[0], files.run_id, (space.low, space.high))


def _train(
    cfg: DaggerConfig,
    policy: nn.Module,
    optimizer: torch.optim.Optimizer,
    dataset: AggregatedDataset,
    generator: torch.Generator,
    device: torch.device,
) -> dict[str, float]:
    """One iteration's training of `policy` on D, with the run's settings."""
    return train_policy(
        policy,
        optimizer,
        dataset,
        steps=_train_steps(cfg, len(dataset)),
        batch_size=cfg.batch_size,
        generator=generator,
        device=device,
        shift=cfg.augment_shift,
        precision=cfg.precision,
    )


def _close(
    task: Task, cfg: DaggerConfig, files: RunFiles, rows: list[dict[str, Any]], best: int, stopped: bool
) -> None:
    """The closing line, and the learning curve once the last iteration is done."""
    if stopped:
        tqdm.write(f"stopped after iteration {len(rows)}, as the person asked; --resume continues the run")
    elif rows and len(rows) == cfg.iterations:
        plot_learning_curve(rows, files.models_dir / LEARNING_CURVE_FILE, title=f"DAgger on {task.name}")
        tqdm.write(
            f"done: {len(rows)} iterations; best is iteration {best} (validation success "
            f"{rows[best - 1]['val_success_rate']:.2f}), saved as {files.models_dir / BEST_FILE}"
        )


def demonstrations(path: str, task: Task, env: gym.Env) -> Collected:
    """A shard of `task`'s demonstrations (any run's, e.g. a person's) as one iteration's collection."""
    space = env.action_space
    shard = load_shard(
        path, task.name, env.observation_space.shape, space.shape[0], action_bounds=(space.low, space.high)
    )
    images, labels = shard["images"], shard["actions"]
    if len(images) < MIN_FIRST_SAMPLES:
        raise DatasetError(
            f"{path}: {len(images)} demonstration(s); iteration 1 needs {MIN_FIRST_SAMPLES} or more to train on"
        )
    return Collected(images, labels, expert_share=1.0, env_steps=0, takeovers=0, phases={}, stopped=False)


@dataclass
class Teacher:
    """Where a run collects and who labels: the task's expert in the run's env, or a person in a window.

    Attributes:
        env: the env collection plays in.
        expert: labels each state (a person's keys, for a person).
        gate: who acts at each step, and which steps are labelled.
        cfg: the run's settings (mixing, steps per iteration, noise).
        demos: iteration 1's data, when given as demonstrations (--demos).
        window: the person's window, if a person teaches.
    """

    env: gym.Env
    expert: Expert
    gate: Gate
    cfg: DaggerConfig
    demos: Collected | None = None
    window: TeachingWindow | None = None

    def collect(self, iteration: int, act: Actor, beta: float, rng: np.random.Generator) -> Collected:
        """Iteration `iteration`'s labelled steps: the student `act` and the expert mixed with weight `beta`."""
        if iteration == 1 and self.demos is not None:
            return self.demos
        if self.window is not None:
            self.window.begin(iteration)
        cfg = self.cfg
        return collect(
            self.env,
            self.expert,
            act,
            beta=beta,
            mixing=cfg.mixing,
            steps=cfg.steps_per_iter,
            rng=rng,
            noise=cfg.explore_noise,
            gate=self.gate,
        )


def _open_run(
    task: Task, cfg: DaggerConfig, kwargs: TaskKwargs, device: torch.device, run: contextlib.ExitStack
) -> tuple[gym.Env, Teacher, RunFiles, int, Validator, SummaryWriter | None]:
    """Build the env and the teacher, open the run's files and start its validator, each closed when `run` ends.

    Returns:
        (env, teacher, files, the iterations already complete, validator, TensorBoard writer or None).
    """
    env = task.make_env(**kwargs.env)
    run.callback(env.close)
    demos = demonstrations(cfg.demos, task, env) if cfg.demos else None
    if cfg.expert != "privileged":
        if task.teaching is None:
            raise ValueError(f"--expert {cfg.expert}: the task {task.name} declares no keys to teach it with")
        window = open_window(task.make_env, kwargs.env, task.teaching, cfg.fps, headless=cfg.expert == "scripted")
        run.callback(window.close)
        if cfg.expert == "scripted":
            window.before_step = ScriptedPerson(task.make_expert(window.env, **kwargs.expert))
        teacher = Teacher(window, window.label, PersonGate(window), cfg, demos, window)
    else:
        expert = task.make_expert(env, **kwargs.expert)
        teacher = Teacher(env, expert, cfg.make_gate(env.action_space.high), cfg, demos)
    files = RunFiles(task.name, cfg)
    done = files.open()
    run.callback(files.close)
    if done and cfg.expert != "privileged":
        tqdm.write("its labels came from a person: the iterations to come depend on them, not on --seed alone")
    seeds = range(VALIDATION_SEED, VALIDATION_SEED + cfg.val_episodes)
    if cfg.num_envs > 0:
        pool = EnvPool(task, kwargs.env, cfg.num_envs)
        run.callback(pool.close)
        validator: Validator = BackgroundValidator(pool, seeds, device)
    else:
        validator = Validator(env, task, seeds, device)
    run.callback(validator.close)
    board = _tensorboard(task, cfg, done) if cfg.tensorboard else None
    if board is not None:
        run.callback(board.close)
    return env, teacher, files, done, validator, board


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
        **{f"samples_{phase}": n for phase, n in sorted(collected.phases.items())},
        "dataset_samples": len(dataset),
        "dataset_bytes": dataset.nbytes,
        "train_loss": fit["train_loss"],
        "val_loss": fit["val_loss"],
        "train_steps_taken": fit["steps"],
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


def _save(
    trained: Trained,
    files: RunFiles,
    kwargs: TaskKwargs,
    rows: list[dict[str, Any]],
    best: int,
    board: SummaryWriter | None,
) -> int:
    """Complete an iteration's row with its validation, save the iteration and report it; return the best."""
    scores, seconds = trained.validation.result()
    row = trained.row | {
        "val_success_rate": scores["success_rate"],
        "val_mean_final_error": scores["mean_final_error"],
        "eval_seconds": seconds,
    }
    log.debug("iteration %d: save", row["iteration"])
    saved = [*rows, row]
    best = files.save_iteration(trained.state, trained.optimizer_state, kwargs, saved, best, trained.shard_digest)
    rows.append(row)  # only once saved: rows are the complete iterations
    if board is not None:
        for key, value in row.items():
            if key != "iteration":
                board.add_scalar(key, value, row["iteration"])
        board.flush()
    tqdm.write(format_row(row))
    release_memory()
    return best


def run_name(task: Task, cfg: DaggerConfig) -> str:
    """The task and every setting that differs from the task's defaults, e.g. franka_pick-beta_base=0.3-seed=1."""
    settings = identifying_settings(cfg)
    if cfg.demos:  # by content, as in the run's identity
        settings["demos"] = settings["demos"].removeprefix("sha256:")[:12]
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
        f"val success {row['val_success_rate']:.2f} error {row['val_mean_final_error']:.2f} | "
        f"s collect {row['collect_seconds']:.1f} train {row['train_seconds']:.1f} eval {row['eval_seconds']:.1f}"
    )
