import dataclasses
import json
import pickle

import numpy as np
import pytest
import torch
from tiny_run import tiny_config

from common import process
from common.checkpoint import load_checkpoint
from common.collection import collect
from common.dagger import run_dagger
from common.dataset import AggregatedDataset
from franka_pick.dagger_franka import Config as FrankaConfig
from path2d.dagger_path2d import Config
from path2d.env import Path2DEnv
from path2d.task import TASK


class _RecordingEnv(Path2DEnv):
    """Keeps every (observation, info) pair it hands out."""

    def reset(self, **kw):
        out = super().reset(**kw)
        self.seen.append(out)
        return out

    def step(self, action):
        obs, r, te, tr, info = super().step(action)
        self.seen.append((obs, info))
        return obs, r, te, tr, info


@pytest.mark.parametrize("mixing", ["blend", "switch"])
def test_stored_image_and_label_come_from_the_same_state(mixing):
    env = _RecordingEnv()
    env.seen = []
    expert = TASK.make_expert(env)
    learner_actions = []

    def learner(obs, info):  # a learner that disagrees with the expert
        a = np.array([0.0, -4.0], np.float32)
        learner_actions.append(a)
        return a

    run = collect(env, expert, learner, beta=0.5, mixing=mixing, steps=60, rng=np.random.default_rng(0))
    images, labels, share = run.images, run.labels, run.expert_share
    # The states shown to the expert, in order: every state but the last one of an ended episode.
    queried = [(obs, info) for obs, info in env.seen if not (info["collision"] or info["success"])]
    assert len(images) == 60 and len(labels) == 60
    for i in range(60):
        obs, info = queried[i]
        np.testing.assert_array_equal(images[i], obs)
        np.testing.assert_allclose(labels[i], expert(info), rtol=1e-6)
    assert learner_actions, "the learner must have acted at beta = 0.5"
    assert 0.2 < share < 0.8


def _run(cfg):
    return run_dagger(TASK, cfg)


def test_two_iteration_run_leaves_models_shards_and_metrics(tmp_path):
    cfg = tiny_config(tmp_path)
    rows = _run(cfg)
    models, data = tmp_path / "models", tmp_path / "data"
    for name in ("model_1.pth", "model_2.pth", "best.pth", "metrics.jsonl", "run.json", "learning_curve.png"):
        assert (models / name).is_file(), name
    assert sorted(p.name for p in data.glob("iter_*")) == ["iter_001.pkl", "iter_002.pkl"]
    lines = [json.loads(line) for line in (models / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == [1, 2] and lines == rows
    assert lines[0]["beta"] == 1.0 and lines[1]["beta"] == pytest.approx(0.9)
    assert lines[1]["dataset_samples"] == 80
    ckpt = load_checkpoint(models / "model_2.pth", "path2d")
    assert ckpt["iteration"] == 2 and ckpt["config"]["iterations"] == 2
    assert ckpt["env"] == {"image_size": 32, "layout_mode": "fixed"}
    policy = TASK.make_policy(**ckpt["policy"])
    policy.load_state_dict(ckpt["state_dict"])
    assert policy(torch.zeros(1, 1, 32, 32, dtype=torch.uint8)).shape == (1, 2)
    d = AggregatedDataset(data, "path2d", (1, 32, 32), 2)
    d.load()
    assert len(d) == 80


def _thread_counts(tmp_path, **settings):
    """(one image, torch threads) of every forward pass of a tiny run's policy, in a process of 2 threads."""
    seen = set()

    def make_policy(**kwargs):
        policy = TASK.make_policy(**kwargs)
        policy.register_forward_pre_hook(lambda _, x: seen.add((len(x[0]) == 1, torch.get_num_threads())))
        return policy

    saved = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        run_dagger(dataclasses.replace(TASK, make_policy=make_policy), tiny_config(tmp_path, **settings))
        assert torch.get_num_threads() == 2  # as it was
    finally:
        torch.set_num_threads(saved)
    return seen


def test_the_policy_acts_with_one_thread_and_trains_with_omp_num_threads(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert _thread_counts(tmp_path) == {(True, 1), (False, 2)}  # acting on one image; training


@pytest.mark.slow  # starts env processes
def test_without_omp_num_threads_a_run_beside_env_processes_trains_with_one_thread(tmp_path, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(process.OtherLoad, "cores", lambda self: 0.0)  # as if nothing else ran: see test_process
    assert _thread_counts(tmp_path / "its own env") == {(True, 1), (False, 2)}
    assert _thread_counts(tmp_path / "an env process", num_envs=1) == {(True, 1), (False, 1)}


def test_val_every_scores_every_kth_iteration_and_the_last_and_only_those_become_best(tmp_path):
    every = _run(tiny_config(tmp_path / "every", iterations=3))
    run_dagger(TASK, tiny_config(tmp_path / "second", iterations=3, val_every=2), stop_after=1)
    second = _run(tiny_config(tmp_path / "second", iterations=3, val_every=2, resume=True))
    assert [r["val_success_rate"] is None for r in second] == [True, False, False]
    assert second[0]["eval_seconds"] is None and second[0]["train_loss"] == every[0]["train_loss"]
    assert [r["val_success_rate"] for r in second[1:]] == [r["val_success_rate"] for r in every[1:]]
    manifest = json.loads((tmp_path / "second" / "models" / "run.json").read_text())
    assert manifest["best_iteration"] in (2, 3)
    # The same data and weights (in shards and checkpoints of another run identity): only the scoring differs.
    ours, theirs = (
        pickle.loads((tmp_path / run / "data" / "iter_003.pkl").read_bytes()) for run in ("second", "every")
    )
    assert np.array_equal(ours["images"], theirs["images"]) and np.array_equal(ours["actions"], theirs["actions"])
    a, b = (
        load_checkpoint(tmp_path / run / "models" / "model_3.pth", "path2d")["state_dict"]
        for run in ("second", "every")
    )
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_existing_run_is_not_overwritten_silently(tmp_path):
    _run(tiny_config(tmp_path, iterations=1))
    before = (tmp_path / "data" / "iter_001.pkl").read_bytes()
    with pytest.raises(FileExistsError, match="--overwrite"):
        _run(tiny_config(tmp_path, iterations=1))
    assert (tmp_path / "data" / "iter_001.pkl").read_bytes() == before


def test_same_seed_gives_the_same_dataset_and_weights(tmp_path):
    a = _run(tiny_config(tmp_path / "a"))
    b = _run(tiny_config(tmp_path / "b"))
    assert [r["train_loss"] for r in a] == [r["train_loss"] for r in b]
    for i in (1, 2):
        name = f"iter_00{i}.pkl"
        assert (tmp_path / "a" / "data" / name).read_bytes() == (tmp_path / "b" / "data" / name).read_bytes()
    wa = load_checkpoint(tmp_path / "a" / "models" / "model_2.pth", "path2d")["state_dict"]
    wb = load_checkpoint(tmp_path / "b" / "models" / "model_2.pth", "path2d")["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_training_configs_hand_their_settings_to_env_expert_and_policy():
    kwargs = Config(layout_mode="random", policy="image-bn").task_kwargs()
    assert kwargs.env == {"image_size": 64, "layout_mode": "random"}
    assert kwargs.policy == {"image_size": 64, "batch_norm": True, "field": False}
    assert kwargs.expert == {"formula": "robust", "kp1": 1.0, "kp2": 2.0, "obstacle_clip": 150.0, "d": 20.0}
    kwargs = FrankaConfig(variant="sort").task_kwargs()
    assert kwargs.env == {
        "image_size": 64,
        "obj_range": 0.15,
        "distance_threshold": 0.05,
        "variant": "sort",
        "goal_mode": "fixed",
        "success": "near",
    }
    assert kwargs.expert == {}


def test_tensorboard_gets_every_metric_of_every_iteration_in_a_folder_named_by_the_settings(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    rows = run_dagger(TASK, tiny_config(tmp_path, seed=3, tensorboard=str(tmp_path / "tb")))
    (folder,) = (tmp_path / "tb").iterdir()
    # --iterations is left out: a resume with more iterations goes on in the same folder.
    expected = "path2d-steps_per_iter=40-train_steps=15-batch_size=16-val_episodes=2-image_size=32-seed=3"
    assert folder.name == expected
    board = EventAccumulator(str(folder))
    board.Reload()
    for key in ("beta", "expert_share", "dataset_samples", "train_loss", "val_success_rate", "train_seconds"):
        events = board.Scalars(key)
        assert [e.step for e in events] == [r["iteration"] for r in rows]
        assert [e.value for e in events] == pytest.approx([r[key] for r in rows], rel=1e-6)  # stored as float32
