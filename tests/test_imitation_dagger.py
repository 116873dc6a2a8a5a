"""bench.imitation_dagger: each of imitation's rounds ends its last episode where its labelled steps run out."""

import numpy as np

from bench.imitation_dagger import RoundBudget
from path2d.task import TASK


def test_a_round_cuts_its_last_episode_short_and_the_expert_reads_the_latest_state():
    env = RoundBudget(TASK.make_env())
    obs, info = env.reset(seed=3)
    assert env.info is info
    env.left = 3
    ends = [env.step(np.zeros(2, np.float32))[3] for _ in range(3)]
    assert ends == [False, False, True] and env.info["robot"] is not info["robot"]
    env.close()
