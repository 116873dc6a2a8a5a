from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import franka_pick  # noqa: F401  (registers FrankaPick-v0)
from franka_pick.env import PUSH_START, PUSH_STEPS, FrankaPickEnv
from franka_pick.expert import FSMExpert
from franka_pick.scene import OBJECT_SIZE, SORT_GOALS

CORNERS = ((0.0, -0.15), (0.0, 0.15), (0.15, -0.15), (0.15, 0.15))


@pytest.fixture(scope="module")
def env() -> Iterator[FrankaPickEnv]:
    e = FrankaPickEnv()
    yield e
    e.close()


def project(env: FrankaPickEnv, point: np.ndarray) -> tuple[float, float]:
    """(row, column) of a world point in the observation image."""
    view = np.array(env.camera.view_matrix()).reshape(4, 4).T
    projection = np.array(env.camera.projection_matrix()).reshape(4, 4).T
    clip = projection @ view @ np.append(point, 1.0)
    x, y = clip[:2] / clip[3]
    return (1.0 - y) / 2 * env.image_size, (x + 1.0) / 2 * env.image_size


def run_expert(env: FrankaPickEnv, seed: int, steps: int) -> tuple[np.ndarray, dict]:
    """Let the expert drive up to `steps` steps; returns the observations and the last info."""
    obs, info = env.reset(seed=seed)
    expert = FSMExpert()
    frames = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(expert(info))
        frames.append(obs)
        if terminated or truncated:
            break
    return np.array(frames), info


@pytest.mark.filterwarnings("ignore:.*alternative render modes")
def test_passes_gymnasium_env_checker():
    check_env(FrankaPickEnv(), skip_render_check=True)
    # Not through gym.make: with a spec, check_env would also open render_mode="human", the GUI.
    check_env(FrankaPickEnv(render_mode="rgb_array"))
    check_env(FrankaPickEnv(success="placed"), skip_render_check=True)


def test_registered_spaces_and_info():
    env = gym.make("FrankaPick-v0", image_size=48)
    obs, info = env.reset(seed=3)
    assert obs.shape == (1, 48, 48) and obs.dtype == np.uint8
    assert env.observation_space.shape == (1, 48, 48)
    assert env.action_space.shape == (4,) and np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert {"ee", "fingers", "object", "goal", "distance", "grasp", "placed", "success"} <= set(info)
    np.testing.assert_allclose(info["goal"], (0.2, 0.0, OBJECT_SIZE / 2))
    env.close()


def test_same_seed_same_episode_on_a_fresh_or_a_used_env(env):
    frames_a, info_a = run_expert(env, seed=11, steps=25)
    run_expert(env, seed=12, steps=25)
    frames_b, info_b = run_expert(env, seed=11, steps=25)
    fresh = FrankaPickEnv()
    frames_c, info_c = run_expert(fresh, seed=11, steps=25)
    fresh.close()
    np.testing.assert_array_equal(frames_a, frames_b)
    np.testing.assert_array_equal(frames_a, frames_c)
    np.testing.assert_array_equal(info_a["object"], info_c["object"])
    _, other = env.reset(seed=12)
    _, again = env.reset(seed=11)
    assert not np.allclose(other["object"], again["object"])


def test_unseeded_resets_continue_the_seeded_stream():
    a, b = FrankaPickEnv(), FrankaPickEnv()
    a.reset(seed=5)
    b.reset(seed=5)
    np.testing.assert_array_equal(a.reset()[1]["object"], b.reset()[1]["object"])
    a.close()
    b.close()


def test_starts_are_uniform_over_the_range_and_at_rest(env):
    starts = np.array([env.reset(seed=s)[1]["object"] for s in range(100)])
    assert np.all(starts[:, 0] >= 0.0) and np.all(starts[:, 0] <= 0.15)
    assert np.all(np.abs(starts[:, 1]) <= 0.15)
    np.testing.assert_allclose(starts[:, 2], OBJECT_SIZE / 2)
    assert starts[:, 0].max() - starts[:, 0].min() > 0.1 and starts[:, 1].max() - starts[:, 1].min() > 0.2
    _, info = env.reset(seed=0)
    _, _, _, _, after = env.step(np.zeros(4))
    np.testing.assert_allclose(after["object"], info["object"], atol=1e-3)


@pytest.mark.parametrize("corner", CORNERS)
def test_camera_sees_the_cube_at_each_corner_of_the_start_range(env, corner):
    opposite = (0.15 - corner[0], -corner[1])
    obs, info = env.reset(seed=0, options={"object_xy": corner})
    without, _ = env.reset(seed=0, options={"object_xy": opposite})
    row, col = project(env, info["object"])
    assert 2 <= row < env.image_size - 2 and 2 <= col < env.image_size - 2
    r, c = int(row), int(col)
    changed = np.abs(obs[0].astype(int) - without[0])[r - 2 : r + 3, c - 2 : c + 3] > 20
    assert changed.sum() >= 4, "the cube does not show where it projects"


def test_gripper_is_in_view_at_the_start(env):
    _, info = env.reset(seed=0)
    row, col = project(env, info["ee"])
    assert 0 <= row < env.image_size and 0 <= col < env.image_size


def test_goal_marker_looks_different_from_the_cube_and_does_not_collide(env):
    obs, info = env.reset(seed=0, options={"object_xy": (0.1, 0.1)})
    row, col = (int(v) for v in project(env, info["object"]))
    cube = obs[0, row - 1 : row + 2, col - 1 : col + 2].astype(int)
    row, col = (int(v) for v in project(env, info["goal"] - (0.0, 0.0, OBJECT_SIZE / 2)))
    goal = obs[0, row - 1 : row + 2, col - 1 : col + 2].astype(int)
    assert abs(np.median(cube) - np.median(goal)) > 25
    marker = env.sim._bodies_idx["goal_marker_cube"]
    assert env.sim.physics_client.getCollisionShapeData(marker, -1) == ()


def test_robot_is_drawn_with_its_low_polygon_collision_meshes(env):
    shapes = env.sim.physics_client.getVisualShapeData(env.sim._bodies_idx["panda"])
    meshes = [s[4].decode() for s in shapes if s[4]]
    assert meshes and all("/collision/" in m for m in meshes)


def test_truncated_after_max_steps_and_rejects_bad_input():
    env = FrankaPickEnv(max_steps=3)
    env.reset(seed=0)
    for k in range(3):
        _, reward, terminated, truncated, info = env.step(np.zeros(4))
        assert not terminated and truncated == (k == 2) and reward == -1.0
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0, 0.0, 0.0]))
    env.close()
    with pytest.raises(ValueError):
        FrankaPickEnv(render_mode="video")


def test_human_mode_without_a_display_raises_instead_of_ending_the_process(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(RuntimeError, match="display"):
        FrankaPickEnv(render_mode="human")


def test_rgb_array_render_is_a_frame_and_none_mode_warns(env):
    rgb = FrankaPickEnv(render_mode="rgb_array", render_size=96)
    rgb.reset(seed=0)
    frame = rgb.render()
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8
    rgb.close()
    with pytest.warns(UserWarning):
        assert env.render() is None


def test_expert_succeeds_on_seeded_episodes(env):
    for seed in range(5):
        _, info = run_expert(env, seed=seed, steps=env.max_steps)
        assert info["success"], f"seed {seed}"
        assert info["distance"] < env.distance_threshold


@pytest.fixture(scope="module")
def sort_env() -> Iterator[FrankaPickEnv]:
    e = FrankaPickEnv(variant="sort")
    yield e
    e.close()


def test_sort_draws_both_shapes_each_with_its_goal_and_shows_both_goals(sort_env):
    shapes = []
    for seed in range(40):
        _, info = sort_env.reset(seed=seed)
        shapes.append(info["shape"])
        np.testing.assert_allclose(info["goal"], SORT_GOALS[info["shape"]])
    assert 10 <= shapes.count("sphere") <= 30 and shapes.count("cube") + shapes.count("sphere") == 40
    assert {"goal_marker_cube", "goal_marker_sphere"} <= set(sort_env.sim._bodies_idx)
    _, again = sort_env.reset(seed=7)
    assert again["shape"] == shapes[7]


def test_sort_shapes_look_different_at_the_same_place(sort_env):
    xy = (0.08, 0.05)
    cube, info = sort_env.reset(seed=0, options={"object_xy": xy, "shape": "cube"})
    sphere, _ = sort_env.reset(seed=0, options={"object_xy": xy, "shape": "sphere"})
    row, col = (int(v) for v in project(sort_env, info["object"]))
    window = (slice(None), slice(row - 4, row + 5), slice(col - 4, col + 5))
    assert np.abs(cube[window].astype(int) - sphere[window]).sum() > 200
    np.testing.assert_array_equal(
        np.delete(cube[0], np.s_[row - 4 : row + 5], axis=0), np.delete(sphere[0], np.s_[row - 4 : row + 5], axis=0)
    )
    with pytest.raises(ValueError, match="shape"):
        sort_env.reset(seed=0, options={"shape": "cone"})


def test_expert_sorts_both_shapes(sort_env):
    expert = FSMExpert()
    for shape in ("cube", "sphere"):
        obs, info = sort_env.reset(seed=3, options={"shape": shape})
        for _ in range(sort_env.max_steps):
            obs, _, terminated, truncated, info = sort_env.step(expert(info))
            if terminated or truncated:
                break
        assert info["success"] and info["shape"] == shape, shape
        assert np.linalg.norm(info["object"] - np.array(SORT_GOALS[shape])) < sort_env.distance_threshold


def test_random_goal_moves_the_marker_keeps_starts_away_and_is_reproducible():
    env = FrankaPickEnv(goal_mode="random")
    goals = []
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        goals.append(info["goal"][:2])
        assert np.linalg.norm(info["object"][:2] - info["goal"][:2]) >= 0.1
        marker = env.sim.get_base_position("goal_marker_cube")
        np.testing.assert_allclose(marker[:2], info["goal"][:2], atol=1e-6)
        row, col = (int(v) for v in project(env, info["goal"] - (0.0, 0.0, OBJECT_SIZE / 2)))
        assert abs(int(obs[0, row, col]) - 75) < 20, "the goal square does not show where it is"
    goals = np.array(goals)
    assert np.ptp(goals[:, 0]) > 0.1 and np.ptp(goals[:, 1]) > 0.2
    _, again = env.reset(seed=4)
    np.testing.assert_array_equal(again["goal"][:2], goals[4])
    expert = FSMExpert()
    _, info = env.reset(seed=2)
    for _ in range(env.max_steps):
        _, _, terminated, truncated, info = env.step(expert(info))
        if terminated or truncated:
            break
    assert info["success"]
    env.close()
    with pytest.raises(ValueError, match="pick"):
        FrankaPickEnv(variant="sort", goal_mode="random")


def test_a_push_moves_the_arm_once_at_a_seeded_step_whatever_the_driver_commands():
    pushed, plain = FrankaPickEnv(push=0.1), FrankaPickEnv()
    still = np.zeros(4, dtype=np.float32)  # a driver that holds the arm where it is
    tracks = {}
    for name, e in (("pushed", pushed), ("plain", plain), ("again", pushed)):
        _, info = e.reset(seed=3)
        start = info["object"]
        ee = [info["ee"]]
        for _ in range(PUSH_START[1] + PUSH_STEPS + 3):
            ee.append(e.step(still)[4]["ee"])
        tracks[name] = (start, np.array(ee))
    np.testing.assert_array_equal(tracks["pushed"][0], tracks["plain"][0])  # the same start
    np.testing.assert_array_equal(tracks["pushed"][1], tracks["again"][1])  # the same push for the same seed
    plain_moves = np.linalg.norm(np.diff(tracks["plain"][1][:, :2], axis=0), axis=1)
    moves = np.linalg.norm(np.diff(tracks["pushed"][1][:, :2], axis=0), axis=1)
    assert plain_moves.max() < 0.005, "holding still does not move the arm"
    # The hand lags its aim: it follows 55-80% of the push in the push's two steps.
    assert 0.05 < np.linalg.norm(tracks["pushed"][1][-1, :2] - tracks["pushed"][1][0, :2]) < 0.11
    assert (moves > 0.01).sum() >= 1 and np.flatnonzero(moves > 0.01)[0] >= PUSH_START[0]
    pushed.close()
    plain.close()
    with pytest.raises(ValueError, match="push"):
        FrankaPickEnv(push=-0.1)
