import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import path2d  # noqa: F401  (registers Path2D-v0)
from path2d.env import Path2DEnv


def test_passes_gymnasium_env_checker():
    check_env(Path2DEnv(), skip_render_check=True)
    check_env(Path2DEnv(render_mode="rgb_array"))


def test_registered_and_observation_is_grayscale_image():
    import gymnasium as gym

    env = gym.make("Path2D-v0", image_size=48)
    obs, info = env.reset(seed=3)
    assert obs.shape == (1, 48, 48) and obs.dtype == np.uint8
    assert {"robot", "goal", "obstacles", "distance"} <= set(info)


def test_same_seed_same_episode_other_seed_other_start():
    a, b = Path2DEnv(), Path2DEnv()
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    for _ in range(5):
        oa, *_ = a.step(np.array([1.0, -2.0]))
        ob, *_ = b.step(np.array([1.0, -2.0]))
    np.testing.assert_array_equal(oa, ob)
    _, ic = a.reset(seed=12)
    assert not np.allclose(ia["robot"], ic["robot"])


def test_starts_are_in_free_space_away_from_the_goal():
    env = Path2DEnv()
    for seed in range(200):
        _, info = env.reset(seed=seed)
        assert not env.collides(info["robot"], env.start_clearance)
        assert info["distance"] >= env.min_start_distance


def test_robot_is_visible_and_moves_in_the_image():
    env = Path2DEnv()
    obs0, _ = env.reset(seed=0, options={"start": (100.0, 110.0)})
    robot_gray = 76  # 0.2989 * 255 for pure red
    assert np.sum(np.abs(obs0.astype(int) - robot_gray) < 25) >= 4
    obs1, *_ = env.step(np.array([4.0, 0.0]))
    assert np.abs(obs1.astype(int) - obs0).sum() > 0


def test_action_is_clipped_to_max_speed():
    env = Path2DEnv()
    _, info0 = env.reset(seed=0, options={"start": (100.0, 110.0)})
    _, _, _, _, info1 = env.step(np.array([300.0, 400.0]))
    assert np.linalg.norm(info1["robot"] - info0["robot"]) == pytest.approx(env.max_speed)


def test_collision_with_border_terminates_as_failure():
    env = Path2DEnv()
    env.reset(seed=0, options={"start": (20.0, 180.0)})
    for _ in range(10):
        _, reward, terminated, truncated, info = env.step(np.array([-4.0, 0.0]))
        if terminated:
            break
    assert terminated and info["collision"] and not info["success"] and reward == -1.0


def test_reaching_the_goal_terminates_as_success_and_time_limit_truncates():
    env = Path2DEnv(max_steps=3)
    env.reset(seed=0, options={"start": (162.0, 93.0)})
    _, reward, terminated, truncated, info = env.step(np.array([0.0, -4.0]))
    assert terminated and info["success"] and info["distance"] <= 10.0 and reward == 1.0
    env.reset(seed=0, options={"start": (100.0, 110.0)})
    for _ in range(3):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
    assert truncated and not terminated


def test_rgb_render_is_a_frame():
    env = Path2DEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame[0, 0] == [0, 0, 255]).all()  # the border is blue


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="render_mode"):
        Path2DEnv(render_mode="window")
    with pytest.raises(ValueError, match="image_size"):
        Path2DEnv(image_size=8)
    env = Path2DEnv()
    with pytest.raises(ValueError, match="collides"):
        env.reset(options={"start": (10.0, 10.0)})


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display"):
        Path2DEnv(render_mode="human")
