"""bench.franka_push: every policy meets the same pushed test episodes, scored on its own states and the expert's."""

import numpy as np
import pytest
import torch

from bench.franka_push import Config, PushTest
from bench.jobs import changed_settings
from franka_pick.dagger_franka import Config as FrankaConfig
from franka_pick.task import TASK


@pytest.mark.slow  # plays Franka episodes
def test_pushed_episodes_are_the_same_for_every_policy_and_scored_on_both_state_sets():
    seeds = range(1)
    pushed, again = PushTest(FrankaConfig(), 0.1, seeds), PushTest(FrankaConfig(), 0.1, seeds)
    assert [e.length for e in pushed.expert] == [e.length for e in again.expert]
    np.testing.assert_array_equal(pushed.expert_images, again.expert_images)
    torch.manual_seed(0)
    policy = TASK.make_policy()
    first, second = pushed.score(policy), again.score(policy)
    assert first == second and 0 <= first["successes"] <= 1
    assert first["mse_own_states"] > 0 and first["mse_expert_states"] > 0
    unpushed = PushTest(FrankaConfig(), 0.0, seeds)
    assert not np.array_equal(unpushed.expert_images[-1], pushed.expert_images[-1])
    for test in (pushed, again, unpushed):
        test.env.close()


def test_config_refuses_a_push_the_arm_cannot_make_and_unknown_methods():
    with pytest.raises(ValueError, match="--push"):
        Config(push=0.5)
    with pytest.raises(ValueError, match="--methods"):
        Config(methods="bc,dagger")
    assert Config().method_names == ["bc", "dagger_blend"]


@pytest.mark.slow  # plays a Franka episode
def test_training_flags_reach_the_test_env_and_may_not_set_the_seed():
    changes = changed_settings(FrankaConfig(), "--success placed --precision bf16", "--training", "prog", "--seeds")
    assert changes == {"success": "placed", "precision": "bf16"}
    test = PushTest(FrankaConfig(**changes), 0.0, range(1))
    assert test.env.unwrapped.success == "placed"
    test.env.close()
    with pytest.raises(ValueError, match="--seeds sets the seeds"):
        changed_settings(FrankaConfig(), "--seed 3", "--training", "prog", "--seeds")
    with pytest.raises(SystemExit):
        changed_settings(FrankaConfig(), "--success nowhere", "--training", "prog", "--seeds")
