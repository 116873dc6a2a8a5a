import json

from common.checkpoint import load_policy
from common.dagger import run_dagger
from franka_pick.dagger_franka import Config
from franka_pick.task import TASK


def test_two_iteration_franka_run_leaves_models_shards_and_metrics(tmp_path):
    cfg = Config(iterations=2, steps_per_iter=30, train_steps=5, batch_size=8, val_episodes=1, image_size=32,
                 models_dir=str(tmp_path / "m"), data_dir=str(tmp_path / "d"), progress=False, device="cpu")
    env_kwargs = {"image_size": 32, "obj_range": cfg.obj_range, "distance_threshold": cfg.distance_threshold,
                  "task": "pick", "goal": "fixed"}
    rows = run_dagger(TASK, cfg)
    assert [r["iteration"] for r in rows] == [1, 2] and rows[1]["beta"] == 0.3
    for name in ("model_1.pth", "model_2.pth", "best.pth", "metrics.jsonl", "run.json"):
        assert (tmp_path / "m" / name).is_file()
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["iter_001.pkl", "iter_002.pkl"]
    assert json.loads((tmp_path / "m" / "run.json").read_text())["completed_iterations"] == 2
    policy, ckpt = load_policy(tmp_path / "m" / "model_2.pth", TASK)
    assert ckpt["env"] == env_kwargs and policy.head[-1].out_features == 4
