"""The settings of a DAgger run, and of the builders they feed: the leaf that every other module may import.

A training script's flags are the fields of its task's Config, a DaggerConfig subclass; --help
lists them in groups, one per class that declares them (the task's, the run's, the collection
schemes'). Validation here is what a value alone or with the others decides, before anything is
built or written; what needs the env, the files or the device is checked where those are opened.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from common.beta import SCHEDULES, beta_schedule
from common.cli import SEED_LIMIT, arg, as_flags, check_choices, check_finite, check_range
from common.fileio import check_folder_writable
from common.image import MAX_IMAGE_SIZE, MIN_IMAGE_SIZE

EXPERTS = ("privileged", "human", "scripted")
MIXING_MODES = ("blend", "switch")
LABELINGS = ("all", "expert")
LR_SCHEDULES = ("constant", "cosine")
# --recipe: the training settings each recipe gives their defaults; flags given still override them.
RECIPES: dict[str, dict[str, Any]] = {
    "default": {},
    "report": {"lr": 1e-4, "lr_schedule": "constant", "train_steps": 600, "channels_last": False, "val_every": 1},
}
# Sample 0 of D is held out for validation, so the first iteration needs a second one to train on.
MIN_FIRST_SAMPLES = 2
# fp32: every training pass in float32, the reference. bf16: the forward and backward passes of
# training in bfloat16 autocast (weights, Adam's state and the loss stay float32), the policy and
# its inputs channels-last and Adam fused, the layout and the optimizer that suit those kernels.
# Fast on CPUs with bfloat16 instructions (AVX512-BF16, AMX) and on recent GPUs; its weights
# differ from fp32's in rounding, so its runs are other runs. Acting and validation stay float32.
# Measured on ImagePolicy (both tasks' default CNN); FieldPolicy's spatial softmax would locate
# to about 1/128 of the map in bfloat16, untested.
PRECISIONS = ("fp32", "bf16")
DEVICES = re.compile(r"auto|cpu|cuda(:[0-9]+)?")
MINARI_ID = re.compile(r"(?:[\w:.-]+/)*[\w:.-]+-v\d+")  # a Minari dataset id: (namespace/)name-vN


def check_device(name: str) -> None:
    """Raise ValueError naming --device unless `name` is a device this project runs on, on any machine."""
    if not DEVICES.fullmatch(name):
        raise ValueError(f"--device must be auto, cpu, cuda or cuda:N, got {name!r}")


class TaskKwargs(NamedTuple):
    """The keyword arguments of a task's three builders, as stored in every checkpoint."""

    env: dict[str, Any]
    expert: dict[str, Any]
    policy: dict[str, Any]


@dataclass
class CollectionSettings:
    """The flags of the collection schemes; at their defaults a run collects as the report's DAgger."""

    mixing: str = arg(
        "blend",
        "how pi_i acts: blend, a = beta a* + (1-beta) a_hat (the report's); switch, the expert acts with "
        "probability beta",
        choices=MIXING_MODES,
    )
    explore_noise: float = arg(0.0, "std of Gaussian noise added to the executed action, as a fraction of its bound")
    gate_threshold: float = arg(
        0.0,
        "gated expert: the expert takes over when the action about to be executed differs from its own by more "
        "than this in some component, in units of that component's bound (0: off; see common/collection.py)",
    )
    gate_hold: int = arg(5, "gated expert: steps the expert keeps acting once it takes over")
    gate_drift: float = arg(
        0.0,
        "gated expert: the expert also takes over when the actions of the last --gate-window steps the student "
        "drove add up to more than this away from the expert's in some component, in units of its bound: a "
        "student that errs a little the same way step after step, as one hovering over a spot it never reaches "
        "(0: off; see common/gates.py)",
    )
    gate_window: int = arg(10, "gated expert: the student's steps that --gate-drift sums")
    rollin_steps: int = arg(
        0, "expert roll-in: the expert drives each collection episode's first 0..N steps, N drawn per episode (0: off)"
    )
    rollin_labels: bool = arg(True, "expert roll-in: label the roll-in's steps too")
    ask_rate: float = arg(
        0.0,
        "the robot asks for help: the expert takes over where the CNN's heads (--policy-heads, 2 or more) disagree "
        "more than on all but this share of the states seen so far in the collection, and hands back once the "
        "student's action has agreed with its own for --gate-hold steps in a row; in place of the task's default "
        "gate (0: off; see common/gates.py)",
    )
    labels: str = arg(
        "all",
        "which played steps are labelled: all (DAgger's), or expert: only those the expert drives alone, as a "
        "person labels (HG-DAgger's rule; a collection then plays up to PLAY_LIMIT times its steps, see "
        "common/collection.py)",
        choices=LABELINGS,
    )
    expert: str = arg(
        "privileged",
        "who labels: the task's privileged expert; a person at the keys in a window, who takes over by "
        "holding space and labels only the steps they drive (HG-DAgger; common/human.py); or scripted: that "
        "window driven by a script pressing the keys nearest the expert's action (headless without a display)",
        choices=EXPERTS,
    )
    demos: str = arg(
        "",
        "a shard of demonstrations taken as iteration 1's data instead of collecting it, e.g. a person's "
        "(--expert human --beta-base 1 writes DATA_DIR/iter_001.pkl); its SHA-256, not its path, joins the run's "
        "identity",
    )
    fps: float = arg(
        10.0, "--expert human or scripted: steps per second of the window, a pace a person can follow (0: unpaced)"
    )

    def expert_takes_turns(self) -> bool:
        """Whether the privileged expert drives some steps alone while the student drives others: a gate, the
        robot's requests, a roll-in or the switch coin lets it."""
        return bool(self.gate_threshold or self.ask_rate or self.rollin_steps or self.mixing == "switch")

    def check_collection(self) -> None:
        """Raise ValueError naming the flag of a setting out of range, or of schemes that exclude each other."""
        check_range(self, 0, 1, "explore_noise")
        check_range(self, 0, 2, "gate_threshold")
        check_range(self, 1, 10_000, "gate_hold", "gate_window")
        check_range(self, 0, 1000, "gate_drift")
        check_range(self, 0, 10_000, "rollin_steps")
        check_range(self, 0, 0.9, "ask_rate")
        check_range(self, 0, 1000, "fps")
        if self.demos and not (Path(self.demos).exists() or MINARI_ID.fullmatch(self.demos)):
            raise ValueError(f"--demos: {self.demos} is no file, no folder and no Minari dataset id")
        # A task's default gate gives way to the person's; any other gate or roll-in is refused.
        fields = type(self).__dataclass_fields__
        gated = any(getattr(self, name) != fields[name].default for name in ("gate_threshold", "rollin_steps"))
        if self.expert != "privileged" and gated:
            raise ValueError(f"--expert {self.expert} is its own gate: it excludes --gate-threshold and --rollin-steps")
        if self.ask_rate and self.gate_threshold != fields["gate_threshold"].default:
            raise ValueError("--ask-rate is the robot's gate: it excludes --gate-threshold")
        if self.gate_drift and (not self.gate_threshold or self.ask_rate or self.expert != "privileged"):
            raise ValueError(
                "--gate-drift adds to the privileged expert's distance gate: it needs --gate-threshold and excludes "
                "--ask-rate and a person's gate"
            )


@dataclass
class DaggerConfig(CollectionSettings):
    """Settings of a DAgger run that every task shares; each task's script extends it.

    The collection schemes' settings come from CollectionSettings.
    """

    iterations: int = arg(18, "DAgger iterations N")
    steps_per_iter: int = arg(
        100, "labelled steps T stored per iteration (every step played, unless a gate skips some)"
    )
    beta_schedule: str = arg("exponential", "beta_i schedule", choices=SCHEDULES)
    beta_base: float = arg(0.9, "b: beta_i = b^(i-1) (exponential), b (constant), 1 -> b (linear)")
    recipe: str = arg(
        "default",
        "training recipe: default (the defaults shown), or report (the report's: "
        + as_flags(RECIPES["report"])
        + "); flags given still override it",
        choices=tuple(RECIPES),
        presets=RECIPES,
    )
    lr: float = arg(1e-4, "Adam learning rate (the peak one under --lr-schedule cosine)")
    lr_schedule: str = arg(
        "constant",
        "learning rate over each iteration's steps: constant, or cosine (a linear warm-up, then a cosine decay)",
        choices=LR_SCHEDULES,
    )
    lr_warmup: float = arg(0.1, "--lr-schedule cosine: the share of each iteration's steps that ramp the lr up")
    train_steps: int = arg(600, "gradient steps per iteration, warm-starting from the previous policy")
    retrain_epochs: int = arg(0, "if > 0: retrain from scratch, this many epochs per iteration (the report's way)")
    batch_size: int = arg(64, "minibatch size")
    policy_heads: int = arg(
        1, "dense heads of the CNN on its one trunk, trained alike; it acts with their mean (2 or more: --ask-rate)"
    )
    risk_head: bool = arg(
        False,
        "a head on the CNN's trunk that predicts whether the episode fails from the state, trained on the run's "
        "own outcomes (the shards' stories); under --ask-rate the robot also asks where it predicts failure, "
        "half the requests each (ThriftyDAgger's risk)",
    )
    precision: str = arg(
        "fp32",
        "fp32, or bf16: training passes in bfloat16 autocast, channels-last, fused Adam (fast where the CPU "
        "has bfloat16 instructions, slower where it has not; see PRECISIONS in common/settings.py)",
        choices=PRECISIONS,
    )
    channels_last: bool = arg(
        False,
        "train in the channels-last memory layout: other floats, so another run, and no faster on the CPUs of "
        "docs/studies/run_cost.md (bf16 always trains so)",
    )
    augment_shift: int = arg(0, "translate each training image by up to this many pixels (0: off)")
    takeover_share: float = arg(
        0.0,
        "draw this share of each minibatch from the expert's takeovers, the steps it drove alone among the "
        "student's, and the rest from the other samples (0: uniformly, as DAgger; 0.5: IWR's weighting)",
    )
    val_episodes: int = arg(50, "validation episodes scored after each validated iteration")
    val_every: int = arg(
        1,
        "validate every k-th iteration and the last; the others are saved unscored and never become best.pth",
    )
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
        if self.expert != "privileged" and (self.beta_schedule != "constant" or self.beta_base not in (0.0, 1.0)):
            raise ValueError(
                f"--expert {self.expert}: a person drives alone or not at all; use --beta-schedule constant with "
                "--beta-base 0 (the student drives and the person takes over) or 1 (the person demonstrates)"
            )
        alone = self.expert_takes_turns() or self.beta_base == 1
        if self.labels == "expert" and self.expert == "privileged" and not alone:
            raise ValueError(
                "--labels expert: under --mixing blend the expert never drives alone without a gate "
                "(--gate-threshold) or a roll-in (--rollin-steps)"
            )
        check_range(self, 1, 100_000, "iterations", "val_episodes", "val_every")
        check_range(self, MIN_FIRST_SAMPLES, 100_000, "steps_per_iter")
        check_range(self, 0, 64, "num_envs")
        check_range(self, 1, 4096, "batch_size")
        check_range(self, 1, 16, "policy_heads")
        if self.ask_rate and self.policy_heads < 2:
            raise ValueError("--ask-rate asks where the CNN's heads disagree: give --policy-heads 2 or more")
        check_range(self, 0, 10_000_000, "train_steps", "retrain_epochs")
        check_range(self, 0, 8, "augment_shift")
        check_range(self, 0, 0.95, "takeover_share")
        check_range(self, MIN_IMAGE_SIZE, MAX_IMAGE_SIZE, "image_size")
        check_range(self, 0, SEED_LIMIT - 1, "seed")
        if self.retrain_epochs == 0 and self.train_steps == 0:
            raise ValueError("--train-steps must be >= 1 unless --retrain-epochs is set")
        check_range(self, 0, 0.5, "lr_warmup")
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
        if self.precision == "bf16":
            ineffective["channels_last"] = "has no effect under --precision bf16, which always trains channels-last"
        if self.lr_schedule == "constant":
            ineffective["lr_warmup"] = "has no effect under --lr-schedule constant"
        if not (self.gate_threshold or self.ask_rate):
            ineffective["gate_hold"] = "has no effect without a gate (--gate-threshold or --ask-rate)"
        if not self.gate_drift:
            ineffective["gate_window"] = "has no effect without --gate-drift"
        if not self.rollin_steps:
            ineffective["rollin_labels"] = "has no effect without a roll-in (--rollin-steps)"
        if self.expert == "privileged" and not self.expert_takes_turns():
            ineffective["takeover_share"] = "has no effect where the expert never drives alone beside the student"
        if self.expert != "privileged":
            ineffective["labels"] = f"has no effect with --expert {self.expert}: a person labels only what they drive"
        if self.beta_base == 1:  # beta is 1 at every iteration, under every schedule: the expert always acts
            never = "has no effect when beta is 1 at every iteration (--beta-base 1): the expert always acts"
            # A gate turned off (0) is what behaviour cloning means on a task whose default has one.
            gate = ("gate_threshold", "gate_hold", "gate_drift", "gate_window") if self.gate_threshold else ()
            rollin = ("rollin_steps",) if self.rollin_labels else ()
            for name in ("mixing", "labels", "takeover_share", *gate, *rollin):
                ineffective.setdefault(name, never)
        return ineffective

    def head_kwargs(self) -> dict[str, Any]:
        """The policy builder's keyword arguments for the CNN's extra heads, only those away from one plain head,
        so that the policy settings of the runs and checkpoints before heads existed stay as they were."""
        heads = {"heads": self.policy_heads} if self.policy_heads > 1 else {}
        return heads | ({"risk": True} if self.risk_head else {})

    def task_kwargs(self) -> TaskKwargs:
        """The keyword arguments of task.make_env, task.make_expert and task.make_policy.

        They are stored in every checkpoint, so that replay rebuilds the same env and policy;
        each task's Config adds its own settings.
        """
        return TaskKwargs(env={"image_size": self.image_size}, expert={}, policy={"image_size": self.image_size})
