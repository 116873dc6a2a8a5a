"""The placed success criterion: the cube put down on the goal and let go, not merely brought near it."""

import json
from collections.abc import Iterator

import numpy as np
import pytest
from entry import run_main

from common.rollout import expert_actor, run_episode
from common.task import Episode
from franka_pick.env import MAX_EE_STEP, MAX_STEPS, PLACED_MIN_FINGERS, PLACED_STEPS, FrankaPickEnv
from franka_pick.expert import FSMExpert
from franka_pick.scene import OBJECT_SIZE
from franka_pick.task import TASK, LetGo, Watch, failure, outcome

SEED = 0


@pytest.fixture(scope="module")
def placed_env() -> Iterator[FrankaPickEnv]:
    e = FrankaPickEnv(success="placed")
    yield e
    e.close()


def never_let_go(expert: FSMExpert):
    """The expert until it holds the cube, then carry it to 3 cm above the goal's centre and hold it there."""

    def act(obs, info):
        if not info["grasp"]:
            return expert(info)
        move = (np.asarray(info["goal"]) + (0.0, 0.0, 0.03) - info["object"]) / MAX_EE_STEP
        return np.append(move / max(1.0, np.linalg.norm(move)), -1.0).astype(np.float32)

    return act


def test_a_cube_carried_to_the_goal_and_held_succeeds_when_near_but_not_when_placed(placed_env):
    near_env = FrankaPickEnv()
    expert = FSMExpert()
    episode = run_episode(near_env, TASK, never_let_go(expert), SEED, flags=("grasp",))
    near_env.close()
    assert episode.success and episode.at_end["grasp"], "near: success as the held cube comes within the radius"
    watched = Watch(placed_env)
    episode = run_episode(watched, TASK, never_let_go(expert), SEED, flags=("grasp",))
    info = watched.info
    assert not episode.success and episode.length == MAX_STEPS["placed"] == placed_env.max_steps
    assert info["grasp"] and info["distance"] < placed_env.distance_threshold, "held on the goal all along"
    assert failure(episode, info, watched.let_go, placed_env.distance_threshold) == "held at the end, over the goal"


def test_a_cube_put_down_and_let_go_succeeds_once_it_has_lain_placed_for_some_steps(placed_env):
    expert = FSMExpert()
    _, info = placed_env.reset(seed=SEED)
    placed = []
    for _ in range(placed_env.max_steps):
        _, reward, terminated, truncated, info = placed_env.step(expert(info))
        placed.append(info["placed"])
        if terminated or truncated:
            break
    assert terminated and info["success"] and reward == 0.0
    assert placed[-PLACED_STEPS:] == [True] * PLACED_STEPS and not placed[-PLACED_STEPS - 1]
    assert not info["grasp"] and info["fingers"] > PLACED_MIN_FINGERS
    assert abs(info["object"][2] - OBJECT_SIZE / 2) < 1e-3 and info["distance"] < placed_env.distance_threshold


def test_placed_is_refused_with_closed_fingers_and_lasts_only_while_it_holds(placed_env):
    # A cube lying at rest on the goal at the start: the arm is away from it, but its fingers are closed.
    _, info = placed_env.reset(seed=SEED, options={"object_xy": (0.2, 0.0)})
    assert info["distance"] < 1e-6 and info["fingers"] < PLACED_MIN_FINGERS
    assert not info["placed"] and not info["success"]
    successes = []
    for _ in range(PLACED_STEPS + 3):  # open the fingers up there, and wait
        _, _, terminated, _, info = placed_env.step(np.array([0.0, 0.0, 0.0, 1.0]))
        successes.append(info["success"])
        if terminated:
            break
    # Open after the first step, and placed from then on: a success on the PLACED_STEPS-th step.
    assert successes == [False] * (PLACED_STEPS - 1) + [True] and info["placed"]


def test_success_modes_and_their_episode_lengths():
    assert FrankaPickEnv().max_steps == MAX_STEPS["near"] == 50
    assert FrankaPickEnv(success="placed", max_steps=7).max_steps == 7
    assert MAX_STEPS["placed"] > MAX_STEPS["near"]
    with pytest.raises(ValueError, match="success"):
        FrankaPickEnv(success="touched")


def test_letting_go_in_transit_is_an_early_release(placed_env):
    expert = FSMExpert()
    watched = Watch(placed_env)
    stopped = []

    def stop_once_lifted_then_open(obs, info):
        # Stopped first: let go at the expert's speed, the cube flies on and can land on the goal.
        if stopped or (info["grasp"] and info["object"][2] > 0.035 and info["distance"] > 0.09):
            stopped.append(info["object"])
            return np.array([0.0, 0.0, 0.0, -1.0 if len(stopped) < 5 else 1.0], dtype=np.float32)
        return expert(info)

    episode = run_episode(watched, TASK, stop_once_lifted_then_open, SEED, flags=("grasp",))
    assert stopped and not episode.success and episode.ever["grasp"] and not episode.at_end["grasp"]
    assert watched.let_go == LetGo(opened=True, over_goal=False)
    assert failure(episode, watched.info, watched.let_go, placed_env.distance_threshold) == "early release"


def _episode(grasped: bool, held_at_end: bool) -> Episode:
    return Episode(0, False, 0.1, 80, "timeout", ever={"grasp": grasped}, at_end={"grasp": held_at_end})


ON_GOAL = {"object": np.array([0.2, 0.01, 0.02]), "goal": np.array([0.2, 0.0, 0.02])}
AWAY = {"object": np.array([0.05, 0.1, 0.02]), "goal": np.array([0.2, 0.0, 0.02])}


@pytest.mark.parametrize(
    ("grasped", "held", "last", "let_go", "kind"),
    [
        (False, False, AWAY, None, "never grasped"),
        (True, True, ON_GOAL, LetGo(True, False), "held at the end, over the goal"),
        (True, True, AWAY, None, "held at the end, away from the goal"),
        (True, False, AWAY, LetGo(True, False), "early release"),
        (True, False, AWAY, LetGo(False, False), "dropped in transit"),
        (True, False, AWAY, LetGo(True, True), "let go over the goal, ended off it"),
        (True, False, ON_GOAL, LetGo(True, True), "let go over the goal, on it but not placed at the end"),
        (True, False, {**AWAY, "object": np.array([0.4, 0.0, -0.3])}, LetGo(True, False), "object off the table"),
    ],
)
def test_failures_are_sorted_by_kind(grasped, held, last, let_go, kind):
    assert failure(_episode(grasped, held), last, let_go, 0.05) == kind


def test_sort_failures_at_the_other_shapes_goal_are_wrong_goals_held_or_not():
    other = [np.array([0.05, 0.12, 0.02])]  # within 0.05 of AWAY's object
    for held, let_go in ((True, None), (False, LetGo(True, False))):
        assert failure(_episode(True, held), AWAY, let_go, 0.05, other) == "at the other goal"
    assert (
        failure(_episode(True, False), AWAY, LetGo(True, False), 0.05, [np.array([0.3, -0.1, 0.02])]) == "early release"
    )
    kinds = [
        None,
        "at the other goal",
        "early release",
        "object off the table",
        "never grasped",
        "held at the end, away",
    ]
    assert [outcome(k) for k in kinds] == ["right goal", "wrong goal", "drop", "drop", "timeout", "timeout"]


@pytest.mark.slow  # plays episodes through the entry point
def test_demo_breakdown_counts_the_experts_placements_and_sorts_noisy_failures(tmp_path):
    def demo(*flags):
        out = run_main("franka_pick.demo_expert", "--success", "placed", "--breakdown", *flags)
        assert out.returncode == 0, out.stderr
        return out.stdout

    assert "FSM expert: 2/2 successes" in demo("--episodes", "2", "--seed", "3")
    printed = demo("--episodes", "4", "--action-noise", "0.5", "--json", str(tmp_path / "noisy.json"))
    result = json.loads((tmp_path / "noisy.json").read_text())
    failed = {kind: seeds for kind, seeds in result["breakdown"]["failures"].items()}
    assert failed and sum(map(len, failed.values())) == result["episodes"] - result["successes"]
    for kind, seeds in failed.items():
        assert f"failed, {kind}: {len(seeds)} (seeds {', '.join(map(str, seeds))})" in printed


def test_expert_actor_places_on_the_sort_and_random_goal_tasks():
    for kwargs in ({"variant": "sort"}, {"goal_mode": "random"}):
        env = FrankaPickEnv(success="placed", **kwargs)
        episode = run_episode(env, TASK, expert_actor(TASK.make_expert(env)), 1)
        env.close()
        assert episode.success, kwargs
