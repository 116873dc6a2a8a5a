import json

import numpy as np
import pytest

from common.checkpoint import load_policy
from common.collection import collect
from common.dagger import run_dagger
from franka_pick.dagger_franka import Config
from franka_pick.env import MAX_STEPS, FrankaPickEnv
from franka_pick.task import TASK


class _RecordingEnv(FrankaPickEnv):
    """Keeps every (observation, info) pair it hands out."""

    def reset(self, **kw):
        obs, info = super().reset(**kw)
        self.seen.append((obs, info, False))
        return obs, info

    def step(self, action):
        obs, r, te, tr, info = super().step(action)
        self.seen.append((obs, info, te or tr))
        return obs, r, te, tr, info


def test_stored_camera_image_and_label_come_from_the_same_state():
    env = _RecordingEnv(image_size=32, max_steps=12)
    env.seen = []
    expert = TASK.make_expert(env)
    run = collect(
        env,
        expert,
        lambda obs, info: np.array([0.0, 0.0, 1.0, -1.0]),
        beta=0.5,
        mixing="switch",
        steps=40,
        rng=np.random.default_rng(0),
    )
    images, labels = run.images, run.labels
    # The states shown to the expert, in order: every state but the last one of an ended episode.
    queried = [(obs, info) for obs, info, ended in env.seen if not ended]
    assert sum(ended for *_, ended in env.seen) >= 2, "the run should span several episodes"
    for i in range(40):
        np.testing.assert_array_equal(images[i], queried[i][0])
        np.testing.assert_allclose(labels[i], expert(queried[i][1]), rtol=1e-6)
    env.close()


@pytest.mark.parametrize(
    ("variant", "goal_mode", "success"),
    [
        ("pick", "fixed", "near"),  # the default: the quick subset's Franka run
        *(
            pytest.param(*world, marks=pytest.mark.slow)
            for world in [("sort", "fixed", "near"), ("pick", "random", "near"), ("pick", "fixed", "placed")]
        ),
    ],
)
def test_two_iteration_franka_run_leaves_models_shards_and_metrics(tmp_path, variant, goal_mode, success):
    cfg = Config(
        iterations=2,
        steps_per_iter=30,
        train_steps=5,
        batch_size=8,
        val_episodes=1,
        image_size=32,
        models_dir=str(tmp_path / "m"),
        data_dir=str(tmp_path / "d"),
        device="cpu",
        variant=variant,
        goal_mode=goal_mode,
        success=success,
    )
    rows = run_dagger(TASK, cfg)
    assert [r["iteration"] for r in rows] == [1, 2] and rows[1]["beta"] == pytest.approx(0.3)
    for name in ("model_1.pth", "model_2.pth", "best.pth", "metrics.jsonl", "run.json"):
        assert (tmp_path / "m" / name).is_file()
    assert sorted(p.name for p in (tmp_path / "d").glob("iter_*")) == ["iter_001.pkl", "iter_002.pkl"]
    assert json.loads((tmp_path / "m" / "run.json").read_text())["completed_iterations"] == 2
    policy, ckpt = load_policy(tmp_path / "m" / "model_2.pth", TASK)
    assert ckpt["env"] == {
        "image_size": 32,
        "obj_range": 0.15,
        "distance_threshold": 0.05,
        "variant": variant,
        "goal_mode": goal_mode,
        "success": success,
    }
    assert ckpt["config"]["variant"] == variant and policy.head[-1].out_features == 4
    env = TASK.make_env(**ckpt["env"])  # replay's env: the criterion and its episode length come back
    assert env.success == success and env.max_steps == MAX_STEPS[success]
    env.close()


def test_success_flag_is_checked():
    with pytest.raises(ValueError, match="success"):
        Config(success="touched")


def test_random_goal_is_refused_for_the_sort_task():
    with pytest.raises(ValueError, match="pick"):
        Config(variant="sort", goal_mode="random")
