"""Episodes played in several env processes give exactly the results of one env."""

import pytest

from common.env_pool import EnvPool
from common.rollout import evaluate, expert_actor, policy_actor
from path2d.task import TASK as PATH2D

pytestmark = pytest.mark.slow  # starts env processes


@pytest.mark.parametrize("num_envs", [2, 3])
def test_pool_episodes_equal_serial_episodes(num_envs):
    env_kwargs = {"image_size": 32, "layout_mode": "random"}
    env = PATH2D.make_env(**env_kwargs)
    policy = PATH2D.make_policy(image_size=32)  # an untrained policy: long, varied episodes
    seeds = range(20, 27)
    for act in (policy_actor(policy, "cpu"), expert_actor(PATH2D.make_expert(env))):
        serial = evaluate(env, PATH2D, act, seeds, record=True)
        with EnvPool(PATH2D, env_kwargs, num_envs) as pool:
            parallel = pool.evaluate(act, seeds, record=True)
        assert [e.seed for e in parallel] == list(seeds)
        for a, b in zip(serial, parallel, strict=True):
            assert (a.success, a.final_error, a.length, a.outcome, a.series) == (
                b.success,
                b.final_error,
                b.length,
                b.outcome,
                b.series,
            )
    env.close()
