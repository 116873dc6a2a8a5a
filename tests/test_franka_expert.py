from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from franka_pick.env import FrankaPickEnv
from franka_pick.expert import FSMExpert, Phase
from franka_pick.scene import OBJECT_SIZE

GOAL = np.array([0.2, 0.0, 0.02])


@pytest.fixture(scope="module")
def placed_env() -> Iterator[FrankaPickEnv]:
    e = FrankaPickEnv(success="placed")
    yield e
    e.close()


def info(ee: list[float], obj: list[float], fingers: float = 0.08, grasp: bool = False) -> dict[str, Any]:
    """An info as FrankaPickEnv reports it, goal at the default."""
    return {"ee": np.array(ee), "object": np.array(obj), "goal": GOAL.copy(), "fingers": fingers, "grasp": grasp}


@pytest.mark.parametrize(
    ("state", "phase"),
    [
        (info([0.0, 0.0, 0.2], [0.1, 0.1, 0.02]), Phase.MOVE_TO_OBJECT),
        (info([0.1, 0.1, 0.022], [0.1, 0.1, 0.02]), Phase.GRAB_OBJECT),
        (info([0.1, 0.1, 0.02], [0.1, 0.1, 0.02], fingers=0.04, grasp=True), Phase.MOVE_TO_GOAL),
        # Held inside the success radius: lowered onto the table first, let go once down near the centre.
        (info([0.19, 0.0, 0.04], [0.19, 0.0, 0.04], fingers=0.04, grasp=True), Phase.MOVE_TO_GOAL),
        (info([0.19, 0.0, 0.02], [0.19, 0.0, 0.021], fingers=0.04, grasp=True), Phase.RELEASE_OBJECT),
        (info([0.17, 0.0, 0.02], [0.17, 0.0, 0.021], fingers=0.04, grasp=True), Phase.MOVE_TO_GOAL),
        # Inside the radius and not held: let go (or never held, a cube drawn there at the start).
        (info([0.19, 0.0, 0.06], [0.19, 0.0, 0.04], fingers=0.04), Phase.RELEASE_OBJECT),
        (info([0.0, 0.0, 0.2], [0.19, 0.0, 0.02], fingers=0.0), Phase.RELEASE_OBJECT),
        # Lost: the fingers closed on nothing far above the cube.
        (info([0.1, 0.1, 0.15], [0.05, 0.0, 0.02], fingers=0.0), Phase.MOVE_TO_OBJECT),
    ],
)
def test_phase_is_read_off_the_state(state, phase):
    assert FSMExpert().phase(state) is phase


def test_actions_are_bounded_and_point_the_right_way():
    expert = FSMExpert()
    far = expert(info([0.0, 0.0, 0.2], [0.1, 0.1, 0.02]))
    assert far.dtype == np.float32 and far.shape == (4,)
    assert np.linalg.norm(far[:3]) <= 1.0 + 1e-6 and far[0] > 0 and far[1] > 0 and far[3] > 0
    # Aligned and open over the cube: descend; closed fingers: stay up until open.
    assert expert(info([0.1, 0.1, 0.08], [0.1, 0.1, 0.02]))[2] < 0
    assert expert(info([0.1, 0.1, 0.08], [0.1, 0.1, 0.02], fingers=0.0))[2] >= 0
    assert expert(info([0.1, 0.1, 0.022], [0.1, 0.1, 0.02]))[3] < 0  # grab: close
    carry = expert(info([0.1, 0.1, 0.02], [0.1, 0.1, 0.02], fingers=0.04, grasp=True))
    assert carry[0] > 0 and carry[2] > 0 and carry[3] < 0  # lift towards the goal, keep closed
    assert FSMExpert(max_speed=0.5)(info([0.0, 0.0, 0.2], [0.1, 0.1, 0.02]))[:3] @ far[:3] > 0


def test_expert_lowers_a_held_cube_slowly_then_opens_in_place_then_rises():
    expert = FSMExpert()
    lowering = expert(info([0.2, 0.0, 0.04], [0.2, 0.0, 0.05], fingers=0.04, grasp=True))
    assert lowering[2] < 0 and lowering[3] < 0 and np.linalg.norm(lowering[:3]) <= expert.place_speed + 1e-6
    opening = expert(info([0.2, 0.0, 0.01], [0.2, 0.0, 0.021], fingers=0.04, grasp=True))
    np.testing.assert_array_equal(opening, [0.0, 0.0, 0.0, 1.0])
    rising = expert(info([0.2, 0.0, 0.01], [0.2, 0.0, 0.02], fingers=0.08))
    assert rising[2] > 0 and rising[3] > 0 and rising[0] == rising[1] == 0.0
    # The report's release, kept for a cube drawn inside the radius: open and go to hover height.
    np.testing.assert_allclose(expert(info([0.0, 0.0, 0.2], [0.19, 0.0, 0.02], fingers=0.0)), [0, 0, -1, 1], atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_expert_puts_the_cube_down_on_the_goal_and_lets_go(placed_env, seed):
    expert = FSMExpert()
    _, state = placed_env.reset(seed=seed)
    lowered = []  # the held cube's height whenever the expert lets go of it
    for _ in range(placed_env.max_steps):
        before, action = state, expert(state)
        _, _, terminated, truncated, state = placed_env.step(action)
        if before["grasp"] and not state["grasp"] and action[3] > 0:
            lowered.append(before["object"][2])
        if terminated or truncated:
            break
    assert terminated and state["success"] and not state["grasp"], f"seed {seed}"
    assert lowered and max(lowered) < OBJECT_SIZE / 2 + expert.place_height, "let go above the table"


def test_expert_picks_the_cube_up_again_after_it_is_dropped():
    env = FrankaPickEnv()
    expert = FSMExpert()
    _, state = env.reset(seed=0, options={"object_xy": (0.0, 0.15)})
    while expert.phase(state) is not Phase.MOVE_TO_GOAL:
        _, _, _, _, state = env.step(expert(state))
    for _ in range(2):  # lift it, then let go mid-air
        _, _, _, _, state = env.step(expert(state))
    assert state["grasp"] and state["object"][2] > 0.04
    for _ in range(4):
        _, _, _, _, state = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert expert.phase(state) is Phase.MOVE_TO_OBJECT and not state["success"]
    terminated = False
    for _ in range(env.max_steps):
        _, _, terminated, truncated, state = env.step(expert(state))
        if terminated or truncated:
            break
    assert terminated and state["success"]
    env.close()
