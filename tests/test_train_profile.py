"""bench.train_profile: the profile of a task's default training step."""

from __future__ import annotations

from bench.train_profile import Config, profile_steps


def test_the_profile_times_the_steps_and_finds_the_convolutions_and_their_flops():
    events, seconds, what = profile_steps(Config(task="path2d", steps=2))
    names = {e.key for e in events}
    assert "aten::convolution_backward" in names and "Optimizer.step#Adam.step" in names
    assert seconds > 0 and sum(e.flops for e in events) > 0
    assert what.startswith("path2d: ImagePolicy, minibatch 32")
