"""Train a CNN to pick and place with the Franka from pixels with DAgger, taught by the FSM expert.

python -m franka_pick.dagger_franka                   # the report's b = 0.3 and e = 0.05, T = 600, the gated expert
python -m franka_pick.dagger_franka --recipe report   # the report's lr 1e-4 and 600 Adam steps per iteration too
python franka_pick/dagger_franka.py                   # the same, run as a file
python -m franka_pick.dagger_franka --steps-per-iter 200   # the report's T, with which b = 0.3 learns far less
python -m franka_pick.dagger_franka --variant sort --models-dir models/franka_sort --data-dir data/franka_sort
python -m franka_pick.dagger_franka --success placed --models-dir models/franka_place --data-dir data/franka_place
python -m franka_pick.dagger_franka --variant stack --models-dir models/franka_stack --data-dir data/franka_stack
python -m franka_pick.dagger_franka --help            # every flag and its default
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

from dataclasses import dataclass

from common.cli import arg, as_flags, check_range, new_default
from common.dagger import dagger_main
from common.settings import DaggerConfig, TaskKwargs
from franka_pick.env import MAX_STEPS, SUCCESS_MODES
from franka_pick.scene import GOAL_MODES
from franka_pick.stack import MAX_CUBES, ORDERS, SECOND_CAMERAS, STACK_TOLERANCE, STACK_TRAINING, VIEWS
from franka_pick.task import STACK_ONLY, TASK, VARIANTS, stack_expert_settings, stack_settings


@dataclass
class Config(DaggerConfig):
    """DAgger on franka_pick."""

    iterations: int = new_default(DaggerConfig, "iterations", 20)
    # The report's T is 200. At b = 0.3 the expert's weight is small from the third iteration on, and
    # the early students' episodes run to the time limit without a grasp, so 200 steps hold only a
    # few starts (docs/studies/franka_steps_per_iter.md).
    steps_per_iter: int = new_default(DaggerConfig, "steps_per_iter", 600)
    beta_base: float = new_default(DaggerConfig, "beta_base", 0.3)
    # A cosine learning rate from a peak of 1e-3 over half the report's Adam steps, and validation every
    # other iteration: half the CPU time of the report's settings (--recipe report) at their success
    # (docs/studies/run_cost.md).
    lr: float = new_default(DaggerConfig, "lr", 1e-3, added=1e-4)
    lr_schedule: str = new_default(DaggerConfig, "lr_schedule", "cosine", added="constant")
    train_steps: int = new_default(DaggerConfig, "train_steps", 300, added=600)
    augment_shift: int = new_default(DaggerConfig, "augment_shift", 2)
    # The gated expert: ahead of blend and of BC on every Franka test, with the same labels and steps
    # (docs/studies/gated_expert.md). On path2d it loses to blend, whose default stays.
    # --gate-threshold 0 is the report's DAgger.
    gate_threshold: float = new_default(DaggerConfig, "gate_threshold", 0.5)
    # 50 episodes picked worse iterations of the same runs (docs/studies/franka_wall_time.md).
    val_episodes: int = new_default(DaggerConfig, "val_episodes", 100)
    val_every: int = new_default(DaggerConfig, "val_every", 2, added=1)
    # Validation plays in an env process while the next iteration collects and trains with one thread,
    # each on a core of its own: the weights of validating in the run's env, sooner than with two env
    # processes, which slowed training (docs/studies/franka_wall_time.md). Minibatches of 32 lost
    # success there, so they stay 64.
    num_envs: int = new_default(DaggerConfig, "num_envs", 1)
    models_dir: str = new_default(DaggerConfig, "models_dir", "models/franka_pick")
    data_dir: str = new_default(DaggerConfig, "data_dir", "data/franka_pick")
    variant: str = arg(
        "pick",
        "pick: the cube to the goal; sort: a cube or a sphere, each to its own goal; stack: a tower of --cubes cubes "
        "on the goal, in the order of their shades (see franka_pick/stack.py), trained by default with "
        + as_flags(STACK_TRAINING),
        choices=VARIANTS,
        presets={"stack": STACK_TRAINING},
    )
    cubes: int = arg(3, f"--variant stack: how many cubes the tower has, 1 to {MAX_CUBES}")
    order: str = arg(
        "shade",
        "--variant stack: which cube goes next: shade (cube k on cube k - 1, in the order of their shades) or "
        "nearest (the loose cube nearest the fingers, any cube at any level)",
        choices=ORDERS,
    )
    second_camera: str = arg(
        "beyond",
        "--variant stack: the second camera: beyond (the pick variant's, beyond the goal, the whole table) or tower "
        "(close on the tower, from beyond the goal and its side)",
        choices=tuple(SECOND_CAMERAS),
    )
    stack_align: float = arg(
        0.005, "--variant stack: the expert lowers a cube onto another only once within this of its spot (metres)"
    )
    stack_release: float = arg(
        0.008,
        "--variant stack: and lets go of it only within this (metres); below --stack-align, a cube lowered "
        "between the two is held there, and towers are lost (docs/studies/stack.md)",
    )
    goal_mode: str = arg(
        "fixed",
        "fixed: the goal at (0.2, 0); random: a new goal on the table each episode (pick only)",
        choices=GOAL_MODES,
    )
    obj_range: float = arg(0.15, "the cube starts at 0 <= x <= range, -range <= y <= range (metres)")
    distance_threshold: float = arg(0.05, "e: success when the cube is this close to the goal (metres)")
    success: str = arg(
        "near",
        f"near: the cube's centre within e of the goal, even in the fingers (the report's; {MAX_STEPS['near']}-step "
        f"episodes); placed: put down there, at rest and let go ({MAX_STEPS['placed']}-step episodes)",
        choices=SUCCESS_MODES,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.goal_mode == "random" and self.variant != "pick":
            raise ValueError("--goal-mode random is for --variant pick only")
        if not 0 <= self.obj_range <= 0.2:
            raise ValueError(f"--obj-range must be in [0, 0.2] metres, got {self.obj_range}")
        if self.distance_threshold <= 0:
            raise ValueError(f"--distance-threshold must be positive, got {self.distance_threshold}")
        check_range(self, 1, MAX_CUBES, "cubes")
        check_range(self, 0.001, STACK_TOLERANCE, "stack_align", "stack_release")

    def ineffective_settings(self) -> dict[str, str]:
        """DaggerConfig's, and the variant's: --cubes is the stack's, which has a criterion of its own."""
        ineffective = super().ineffective_settings()
        if self.variant == "stack":
            ineffective["success"] = "has no effect with --variant stack: a tower must stand complete, let go"
        else:
            ineffective |= STACK_ONLY
        return ineffective

    def task_kwargs(self) -> TaskKwargs:
        """The env's image size, start range, success radius and criterion, variant, goal mode; the stack expert's
        tolerances; the CNN's image size and, for the stack's views, its input channels."""
        env = {
            "image_size": self.image_size,
            "obj_range": self.obj_range,
            "distance_threshold": self.distance_threshold,
            "variant": self.variant,
            "goal_mode": self.goal_mode,
            "success": self.success,
            **stack_settings(self),
        }
        views = {"in_channels": VIEWS} if self.variant == "stack" else {}
        policy = {"image_size": self.image_size, **views, **self.head_kwargs()}
        return TaskKwargs(env=env, expert=stack_expert_settings(self), policy=policy)


def main() -> None:
    dagger_main(TASK, Config, __doc__.splitlines()[0], prog="python -m franka_pick.dagger_franka")


if __name__ == "__main__":
    main()
