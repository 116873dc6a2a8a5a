"""franka_pick as the shared DAgger code sees it."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from common.human import Controls, Teaching
from common.task import Episode, Task
from franka_pick.env import PLACED_HEIGHT_TOLERANCE, FrankaPickEnv
from franka_pick.expert import FSMExpert, StackExpert
from franka_pick.model import build_policy
from franka_pick.scene import OBJECT_SIZE
from franka_pick.scene import VARIANTS as PICK_VARIANTS
from franka_pick.stack import FrankaStackEnv

VARIANTS = (*PICK_VARIANTS, "stack")


def make_env(variant: str = "pick", **kwargs: Any) -> FrankaPickEnv:
    """The env of a variant: FrankaPickEnv, or FrankaStackEnv for "stack".

    Args:
        variant: one of VARIANTS.
        kwargs: FrankaPickEnv's settings, and for the stack FrankaStackEnv's own (STACK_ENV_SETTINGS), which
            the other variants refuse.
    """
    if variant == "stack":
        return FrankaStackEnv(**kwargs)
    if stack_only := sorted(STACK_ENV_SETTINGS & set(kwargs)):
        raise ValueError(f"{', '.join(stack_only)}: for the stack variant, not {variant!r}")
    return FrankaPickEnv(variant=variant, **kwargs)


STACK_ENV_SETTINGS = {"cubes", "order", "second_camera"}
"""FrankaStackEnv's keyword arguments beyond FrankaPickEnv's: the configs' fields of those names."""


def stack_settings(config: Any) -> dict[str, Any]:
    """The env keyword arguments of a config's stack settings (--cubes, --order, --second-camera), none for
    another variant."""
    return {name: getattr(config, name) for name in sorted(STACK_ENV_SETTINGS)} if config.variant == "stack" else {}


def stack_expert_settings(config: Any) -> dict[str, Any]:
    """The expert keyword arguments of a config's stack settings (--stack-align, --stack-release)."""
    if config.variant != "stack":
        return {}
    return {"align_tolerance": config.stack_align, "release_tolerance": config.stack_release}


STACK_ONLY = {name: "is for --variant stack" for name in (*STACK_ENV_SETTINGS, "stack_align", "stack_release")}
"""What a config's ineffective_settings says of the stack's settings under another variant."""


def make_expert(env: gym.Env, **kwargs: Any) -> FSMExpert | StackExpert:
    """The FSM expert with the env's success radius, or the stack expert for the stack variant."""
    env = env.unwrapped
    if isinstance(env, FrankaStackEnv):
        return StackExpert(pick=FSMExpert(distance_threshold=env.distance_threshold), **kwargs)
    return FSMExpert(distance_threshold=env.distance_threshold, **kwargs)


def error_series(info: dict[str, Any]) -> dict[str, float]:
    """The two distances of the report's Figure 8: gripper to cube, and cube to goal."""
    return {
        "gripper to object": float(np.linalg.norm(np.asarray(info["ee"]) - np.asarray(info["object"]))),
        "object to goal": float(info["distance"]),
    }


# The end effector's direction per key, in the robot's frame: x away from the base, z up.
MOVES = {"w": (1, 0, 0), "s": (-1, 0, 0), "a": (0, 1, 0), "d": (0, -1, 0), "r": (0, 0, 1), "f": (0, 0, -1)}
MOVES |= {"up": MOVES["w"], "down": MOVES["s"], "left": MOVES["a"], "right": MOVES["d"]}
GRIPPER_KEY = "g"


def steer(controls: Controls, info: dict[str, Any], bound: np.ndarray) -> np.ndarray:
    """Full speed along the keys held; the gripper closed once G is pressed, open again at the next press."""
    move = np.sum([MOVES[key] for key in controls.held if key in MOVES] or [(0, 0, 0)], axis=0).astype(np.float64)
    norm = float(np.linalg.norm(move))
    gripper = -1.0 if GRIPPER_KEY in controls.toggled else 1.0
    return np.append(move / norm if norm else move, gripper)


def keys_for(action: np.ndarray, controls: Controls, bound: np.ndarray) -> tuple[set[str], set[str]]:
    """The move keys along `action`'s larger components, and G when the gripper is to change."""
    hold = {key for key in "wsadrf" if float(np.dot(MOVES[key], action[:3])) > 0.3}
    closed = GRIPPER_KEY in controls.toggled
    return hold, {GRIPPER_KEY} if (action[3] < 0) != closed else set()


TEACHING = Teaching(
    env_kwargs={"render_view": "overview", "render_size": 384},
    steer=steer,
    keys_for=keys_for,
    keys_help=(
        "hold space: take over",
        "W/S or up/down: x",
        "A/D or left/right: y",
        "R/F: up, down",
        "G: close / open the gripper",
    ),
)


def stock_env(image_size: int) -> gym.Env:
    """panda-gym's own PandaPickAndPlace-v3 with the Tiny renderer, its image made by render()."""
    import panda_gym  # noqa: F401  (registers the env; only the speed benchmark needs it)

    n = image_size
    return gym.make("PandaPickAndPlace-v3", render_mode="rgb_array", renderer="Tiny", render_width=n, render_height=n)


# --breakdown of replay and demo_expert: a failed episode is put under the first kind that fits.
#   object off the table    it fell off the table;
#   at the other goal       sort only: it ended within e of the other shape's goal, held or not;
#   never grasped           both fingers never touched the cube at once;
#   held at the end         still in the fingers when time ran out: over the goal (carried there
#                           and never let go, which the near criterion counts a success) or away;
#   early release           the fingers opened on the grasped cube away from the goal (the last
#                           time it left the fingers), and it was not picked up again;
#   dropped in transit      the cube slipped out of closing fingers away from the goal;
#   let go over the goal    the cube left the fingers over the square, and then either ended off
#                           it or lay on it without being placed when time ran out.
# On the sort task each shape's episodes are also counted: right goal (a success), wrong goal (at
# the other goal), drop (off the table, early release, dropped in transit) and timeout (the rest).
DROPS = ("object off the table", "early release", "dropped in transit")
WRONG_GOAL = "at the other goal"
SORT_COLUMNS = ("right goal", "wrong goal", "drop", "timeout")


@dataclass
class LetGo:
    """The last time the cube left the fingers (both touched it, then not).

    Attributes:
        opened: the gripper command of that step opened the fingers (> 0): a release, not a slip.
        over_goal: the cube's centre was within the success radius of the goal's, seen from above.
    """

    opened: bool
    over_goal: bool


class Watch(gym.Wrapper):
    """Keeps the info of the latest step and the last time the cube left the fingers.

    The actor never sees the info of an episode's last step, which tells how it ended.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.info: dict[str, Any] = {}
        self.let_go: LetGo | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, self.info = super().reset(**kwargs)
        self.let_go = None
        return obs, self.info

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        before = self.info
        obs, reward, terminated, truncated, self.info = super().step(action)
        if before["grasp"] and not self.info["grasp"]:
            self.let_go = LetGo(float(np.asarray(action)[3]) > 0, over_goal(before, self.unwrapped.distance_threshold))
        return obs, reward, terminated, truncated, self.info


def over_goal(info: dict[str, Any], radius: float) -> bool:
    """Whether the cube's centre is within `radius` of the goal's, seen from above."""
    return bool(np.linalg.norm(np.asarray(info["object"])[:2] - np.asarray(info["goal"])[:2]) < radius)


def failure(
    episode: Episode,
    last_info: dict[str, Any],
    let_go: LetGo | None,
    radius: float,
    other_goals: Sequence[np.ndarray] = (),
) -> str:
    """What went wrong in a failed episode (the kinds above).

    Args:
        episode: the episode, with the "grasp" flag tracked.
        last_info: the info of its last step.
        let_go: the last time the cube left the fingers, if it did.
        radius: the env's success radius.
        other_goals: the goals of the sort task's other shapes.
    """
    if last_info["object"][2] < 0:
        return "object off the table"
    if any(over_goal({**last_info, "goal": goal}, radius) for goal in other_goals):
        return WRONG_GOAL
    if not episode.ever["grasp"]:
        return "never grasped"
    if episode.at_end["grasp"] or let_go is None:
        return f"held at the end, {'over the goal' if over_goal(last_info, radius) else 'away from the goal'}"
    if not let_go.over_goal:
        return "early release" if let_go.opened else "dropped in transit"
    on_goal = over_goal(last_info, radius) and abs(last_info["object"][2] - OBJECT_SIZE / 2) < PLACED_HEIGHT_TOLERANCE
    return f"let go over the goal, {'on it but not placed at the end' if on_goal else 'ended off it'}"


def outcome(kind: str | None) -> str:
    """The sort breakdown's column of an episode that failed with `kind` (None: it succeeded)."""
    if kind is None:
        return "right goal"
    if kind == WRONG_GOAL:
        return "wrong goal"
    return "drop" if kind in DROPS else "timeout"


class FailureBreakdown:
    """The Franka's common.task.Breakdown: failures by kind with their seeds, grasps, and per shape on the sort task."""

    def __init__(self, env: FrankaPickEnv) -> None:
        self.env = Watch(env)
        self.radius = env.distance_threshold
        self.goals = {shape: np.asarray(goal) for shape, goal in env.scene.goals.items()}
        self.failed: dict[str, list[int]] = {}
        self.by_shape: dict[str, Counter[str]] = {shape: Counter() for shape in self.goals}
        self.grasps = 0

    def record(self, episode: Episode) -> None:
        info, kind = self.env.info, None
        self.grasps += episode.ever["grasp"]
        if not episode.success:
            others = [goal for shape, goal in self.goals.items() if shape != info["shape"]]
            kind = failure(episode, info, self.env.let_go, self.radius, others)
            self.failed.setdefault(kind, []).append(episode.seed)
        self.by_shape[info["shape"]][outcome(kind)] += 1

    def report(self) -> tuple[list[str], dict[str, Any]]:
        kinds = Counter({kind: len(seeds) for kind, seeds in self.failed.items()}).most_common()
        lines = [f"grasped in {self.grasps} episodes"]
        for kind, count in kinds:
            shown = ", ".join(map(str, self.failed[kind][:10])) + (", ..." if count > 10 else "")
            lines.append(f"failed, {kind}: {count} (seeds {shown})")
        summary: dict[str, Any] = {"grasps": self.grasps, "failures": {kind: self.failed[kind] for kind, _ in kinds}}
        if len(self.goals) > 1:
            lines.append(f"{'shape':<8}" + "".join(f"{c:>12}" for c in SORT_COLUMNS) + f"{'episodes':>10}")
            for shape, tally in self.by_shape.items():
                lines.append(
                    f"{shape:<8}" + "".join(f"{tally[c]:>12}" for c in SORT_COLUMNS) + f"{sum(tally.values()):>10}"
                )
            summary["by_shape"] = {shape: {c: t[c] for c in SORT_COLUMNS} for shape, t in self.by_shape.items()}
        return lines, summary


class StackBreakdown:
    """The stack's common.task.Breakdown: failed episodes by how many cubes stood, the cube to move and its phase.

    The phase is the stack expert's at the episode's last state: what it would have been doing.
    """

    def __init__(self, env: FrankaStackEnv) -> None:
        self.env = Watch(env)
        self.expert = make_expert(env)
        self.failed: dict[str, list[int]] = {}
        self.towers: Counter[int] = Counter()

    def record(self, episode: Any) -> None:
        info = self.env.info
        self.towers[int(info["stacked"])] += 1
        if not episode.success:
            doing = "clearing it away" if info["clearing"] else self.expert.phase(info).value
            kind = f"{info['stacked']} stacked, cube {info['cube']}: {doing}"
            self.failed.setdefault(kind, []).append(episode.seed)

    def report(self) -> tuple[list[str], dict[str, Any]]:
        kinds = sorted(self.failed.items(), key=lambda item: -len(item[1]))
        lines = ["cubes stacked at the end: " + ", ".join(f"{n}: {c}" for n, c in sorted(self.towers.items()))]
        for kind, seeds in kinds:
            shown = ", ".join(map(str, seeds[:10])) + (", ..." if len(seeds) > 10 else "")
            lines.append(f"failed, {kind}: {len(seeds)} (seeds {shown})")
        summary = {"stacked": dict(sorted(self.towers.items())), "failures": dict(kinds)}
        return lines, summary


def breakdown(env: FrankaPickEnv) -> FailureBreakdown | StackBreakdown:
    """How the failed episodes of `env`'s variant ended."""
    return StackBreakdown(env) if isinstance(env, FrankaStackEnv) else FailureBreakdown(env)


TASK = Task(
    name="franka_pick",
    env_id="FrankaPick-v0",
    make_env=make_env,
    make_expert=make_expert,
    make_policy=build_policy,
    final_error=lambda info: info["distance"],
    error_series=error_series,
    success_distance=0.05,
    training="franka_pick.dagger_franka",
    teaching=TEACHING,
    flags=("grasp",),
    speed_reference=stock_env,
    breakdown=breakdown,
)
