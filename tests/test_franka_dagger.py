import json

import pytest

from common.checkpoint import load_policy
from common.dagger import run_dagger
from franka_pick.dagger_franka import Config
from franka_pick.task import TASK


@pytest.mark.parametrize(("task", "goal"), [("pick", "fixed"), ("sort", "fixed"), ("pick", "random")])
def test_two_iteration_franka_run_leaves_models_shards_and_metrics(tmp_path, task, goal):
    cfg = Config(iterations=2, steps_per_iter=30, train_steps=5, batch_size=8, val_episodes=1, image_size=32,
                 models_dir=str(tmp_path / "m"), data_dir=str(tmp_path / "d"), progress=False, device="cpu",
                 task=task, goal=goal)
    rows = run_dagger(TASK, cfg)
    assert [r["iteration"] for r in rows] == [1, 2] and rows[1]["beta"] == pytest.approx(0.9)
    for name in ("model_1.pth", "model_2.pth", "best.pth", "metrics.jsonl", "run.json"):
        assert (tmp_path / "m" / name).is_file()
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["iter_001.pkl", "iter_002.pkl"]
    assert json.loads((tmp_path / "m" / "run.json").read_text())["completed_iterations"] == 2
    policy, ckpt = load_policy(tmp_path / "m" / "model_2.pth", TASK)
    assert ckpt["env"] == {"image_size": 32, "obj_range": 0.15, "distance_threshold": 0.05, "task": task, "goal": goal}
    assert ckpt["config"]["task"] == task and policy.head[-1].out_features == 4


def test_random_goal_is_refused_for_the_sort_task():
    with pytest.raises(ValueError, match="pick"):
        Config(task="sort", goal="random")
