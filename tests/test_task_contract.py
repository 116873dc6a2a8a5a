"""Every task of the repository (a folder with a task.py building TASK) keeps the contract of common/task.py."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from common.settings import DaggerConfig
from common.task import Task, load_task, task_names


def test_the_tasks_are_the_folders_with_a_task_module_and_nothing_else_is_one():
    assert task_names() == ["franka_pick", "path2d"]
    with pytest.raises(ValueError, match="no task 'reach': no module reach.task on the path"):
        load_task("reach")
    with pytest.raises(ValueError, match="common.task must build TASK, a common.task.Task named 'common'"):
        load_task("common")


@pytest.fixture(params=task_names())
def task(request) -> Task:
    task = load_task(request.param)
    assert isinstance(task, Task) and task.name == request.param
    assert issubclass(task.config(), DaggerConfig) and task.config().__module__ == task.training
    return task


def test_env_spaces_and_seeded_reset(task):
    env = task.make_env()
    obs_space, act_space = env.observation_space, env.action_space
    assert isinstance(obs_space, gym.spaces.Box) and obs_space.dtype == np.uint8 and len(obs_space.shape) == 3
    assert isinstance(act_space, gym.spaces.Box) and len(act_space.shape) == 1
    obs, info = env.reset(seed=3)
    again, again_info = env.reset(seed=3)
    assert obs in obs_space and np.array_equal(obs, again)
    assert isinstance(info["success"], bool) and not info["success"]
    assert task.final_error(info) == task.final_error(again_info)
    env.close()


def test_info_expert_and_policy_fit_together(task):
    env = task.make_env()
    expert = task.make_expert(env)
    policy = task.make_policy().eval()
    obs, info = env.reset(seed=0)
    for _ in range(5):
        action = expert(info)
        assert action.shape == env.action_space.shape and np.all(np.isfinite(action))
        assert np.all(action >= env.action_space.low - 1e-6) and np.all(action <= env.action_space.high + 1e-6)
        out = env.step(action)
        assert len(out) == 5
        obs, _, terminated, truncated, info = out
        assert isinstance(info["success"], bool) and isinstance(info.get("collision", False), bool)
        assert isinstance(task.final_error(info), float)
        series = task.error_series(info)
        assert series and all(isinstance(v, float) for v in series.values())
        if terminated or truncated:
            obs, info = env.reset(seed=1)
    with torch.no_grad():
        actions = policy(torch.from_numpy(np.stack([obs, obs])))
    assert actions.shape == (2, *env.action_space.shape)
    env.close()


def test_env_renders_rgb_frames(task):
    env = task.make_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.close()
