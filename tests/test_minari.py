"""Every sample's story in the shards, and Minari both ways: a run's D exported exactly, a Minari dataset as --demos."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from entry import run_main
from tiny_run import tiny_config

from common.dagger import run_dagger
from common.dataset import load_shard, shard_path
from common.story import ACTORS, counts
from franka_pick.dagger_franka import Config as FrankaConfig
from path2d.task import TASK

minari = pytest.importorskip("minari", reason="Minari is not installed (pip install -e '.[minari]')")
h5py = pytest.importorskip("h5py", reason="Minari's HDF5 extra is not installed")


def tiny_franka(run_dir: Path, **overrides) -> FrankaConfig:
    """A Franka run of 2 iterations of 30 steps on 32-pixel images, its files under run_dir."""
    settings = dict(iterations=2, steps_per_iter=30, train_steps=5, batch_size=8, val_episodes=1, image_size=32)
    folders = dict(models_dir=str(run_dir / "models"), data_dir=str(run_dir / "data"), device="cpu")
    return FrankaConfig(**(settings | folders | overrides))


def shards_of(cfg) -> list[dict]:
    task = __import__(f"{'franka_pick' if isinstance(cfg, FrankaConfig) else 'path2d'}.task", fromlist=["TASK"]).TASK
    env = task.make_env(**cfg.task_kwargs().env)
    shape, width = env.observation_space.shape, env.action_space.shape[0]
    env.close()
    return [load_shard(shard_path(cfg.data_dir, i), task.name, shape, width) for i in range(1, cfg.iterations + 1)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """A tiny run of each task, the Franka's gated (its default) so that the expert takes over."""
    folder = tmp_path_factory.mktemp("runs")
    configs = {"path2d": tiny_config(folder / "path2d"), "franka_pick": tiny_franka(folder / "franka")}
    for name, cfg in configs.items():
        run_dagger(__import__(f"{name}.task", fromlist=["TASK"]).TASK, cfg)
    return configs


@pytest.mark.parametrize("task", ["path2d", "franka_pick"])
def test_the_story_accounts_for_every_sample_and_gives_the_metrics(runs, task):
    cfg = runs[task]
    rows = [json.loads(line) for line in (Path(cfg.models_dir) / "metrics.jsonl").read_text().splitlines()]
    for shard, row in zip(shards_of(cfg), rows, strict=True):
        story = shard["story"]
        columns, n = story["columns"], len(shard["images"])
        assert all(len(values) == n for values in columns.values())
        assert columns["executed"].shape == shard["actions"].shape
        counted = counts(story)
        assert counted["takeovers"] == row["takeovers"] and counted["env_steps"] == row["env_steps"]
        assert counted["expert_share"] == row["expert_share"]
        assert row["expert_labels"] == n and row["expert_steps"] == counted["expert_steps"]
        assert counted["expert_steps"] == int((columns["actor"] == ACTORS.index("expert")).sum())
        assert {f"samples_{k}": v for k, v in counted["phases"].items()} == {
            k: v for k, v in row.items() if k.startswith("samples_") and k != "samples_added"
        }
        # Steps within a segment follow one another in one episode; an ended episode knows its outcome.
        first = 0
        for last in story["segments"]["last"].tolist():
            assert len(set(columns["episode"][first : last + 1].tolist())) == 1
            assert np.all(np.diff(columns["step"][first : last + 1]) == 1)
            first = last + 1
        assert first == n
        ended = columns["success"] >= 0
        assert np.all(columns["steps_left"][ended] >= 1) and np.all(columns["steps_left"][~ended] == -1)
    for shard, beta in zip(shards_of(cfg), (1.0, cfg.beta_base), strict=True):  # exponential: b^(i-1)
        columns = shard["story"]["columns"]
        weight, actor = columns["weight"], np.array(ACTORS)[columns["actor"]]
        assert shard["story"]["beta"] == beta and set(weight.tolist()) <= {1.0, beta}
        assert np.array_equal(actor == "expert", weight == 1.0) and np.all(actor[weight < 1] == "mixture")


def test_a_shard_of_the_format_before_the_story_still_loads(tmp_path):
    images, actions = np.zeros((3, 1, 8, 8), np.uint8), np.zeros((3, 2), np.float32)
    payload = {"format": "dagger-shard/2", "task": "t", "iteration": 1, "run": "", "images": images, "actions": actions}
    path = tmp_path / "iter_001.pkl"
    path.write_bytes(pickle.dumps(payload, protocol=5))
    shard = load_shard(path, "t", (1, 8, 8), 2)
    assert shard["story"] is None and np.array_equal(shard["images"], images)


@pytest.mark.parametrize("task", ["path2d", "franka_pick"])
def test_an_export_reads_back_bit_for_bit_with_minari(runs, task, tmp_path, monkeypatch):
    cfg = runs[task]
    result = run_main("common.export", cfg.data_dir, "--minari", f"dagger/{task}-v0", "--minari-root", tmp_path)
    assert result.returncode == 0, result.stderr
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = minari.load_dataset(f"dagger/{task}-v0")
    episodes = list(dataset.iterate_episodes())
    shards = shards_of(cfg)
    stories = [s["story"] for s in shards]
    assert len(episodes) == sum(len(s["segments"]["last"]) for s in stories)
    images = np.concatenate([s["images"] for s in shards])
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in episodes]), images)
    labels = np.concatenate([s["actions"] for s in shards])
    assert np.array_equal(np.concatenate([e.actions for e in episodes]), labels)
    for name in ("executed", "actor"):
        exported = np.concatenate([e.infos[name] for e in episodes])
        assert np.array_equal(exported, np.concatenate([s["columns"][name] for s in stories])), name
    lengths = [len(e.actions) for e in episodes]
    segments = np.concatenate([np.diff(np.r_[-1, s["segments"]["last"]]) for s in stories])
    assert lengths == segments.tolist()
    nexts = np.concatenate([s["segments"]["next_observation"] for s in stories])
    assert np.array_equal(np.stack([e.observations[-1] for e in episodes]), nexts)
    assert "dagger_run" in dataset.storage.metadata
    # Every array in one block: chunked, each carried an index that outweighed a short episode.
    chunks = []
    with h5py.File(tmp_path / "dagger" / f"{task}-v0" / "data" / "main_data.hdf5") as file:
        file.visititems(lambda _, item: chunks.append(item.chunks) if isinstance(item, h5py.Dataset) else None)
    assert chunks and not any(chunks)
    assert dataset.spec.env_spec.id == __import__(f"{task}.task", fromlist=["TASK"]).TASK.env_id
    env = dataset.recover_environment()
    assert env.observation_space == dataset.observation_space
    env.close()


def apf_dataset(dataset_id: str, episodes: int = 3, steps: int = 30, image_size: int = 32) -> None:
    """A Minari dataset made as a Minari user would: episodes of gymnasium.make's path2d env driven by the APF
    expert, written with create_dataset_from_buffers (DataCollector would need jax)."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from path2d.task import make_expert

    env = gym.make("Path2D-v0", image_size=image_size)
    expert = make_expert(env.unwrapped)
    buffers = []
    for k in range(episodes):
        obs, info = env.reset(seed=k)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        for _ in range(steps):
            action = expert(info)
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs), actions.append(action), rewards.append(reward)
            terms.append(terminated), truncs.append(truncated)
            if terminated or truncated:
                break
        truncs[-1] = truncs[-1] or not terms[-1]
        buffers.append(
            EpisodeBuffer(
                id=k,
                seed=k,
                observations=np.stack(observations),
                actions=np.stack(actions).astype(np.float32),
                rewards=np.array(rewards),
                terminations=np.array(terms),
                truncations=np.array(truncs),
            )
        )
    minari.create_dataset_from_buffers(
        dataset_id, buffers, env=env, observation_space=env.observation_space, jpeg_encoding=False
    )
    env.close()


def test_a_minari_users_dataset_is_iteration_1_of_a_run(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    apf_dataset("user/apf-v0")
    dataset = minari.load_dataset("user/apf-v0")
    images = np.concatenate([e.observations[:-1] for e in dataset.iterate_episodes()])
    cfg = tiny_config(tmp_path / "run", demos="user/apf-v0", beta_base=1.0, beta_schedule="constant")
    run_dagger(TASK, cfg)
    first = shards_of(cfg)[0]
    assert np.array_equal(first["images"], images)
    assert set(first["story"]["columns"]["actor"].tolist()) == {ACTORS.index("unknown")}
    by_path = tiny_config(tmp_path / "by_path", demos=str(tmp_path / "minari" / "user" / "apf-v0"), beta_base=1.0)
    from common.identity import identifying_settings

    assert identifying_settings(by_path)["demos"] == identifying_settings(cfg)["demos"], "content, not place"


def test_a_dataset_recorded_with_minaris_datacollector_is_iteration_1_of_a_run(tmp_path, monkeypatch):
    pytest.importorskip("jax", reason="minari.DataCollector records steps with jax (minari[create]), not installed")
    from path2d.task import make_expert

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = minari.DataCollector(gym.make("Path2D-v0", image_size=32))
    expert = make_expert(env.unwrapped)
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        for _ in range(25):  # cut short: a truncated episode, as a user's recording may end
            obs, _, terminated, truncated, info = env.step(expert(info))
            if terminated or truncated:
                break
    dataset = env.create_dataset("user/collected-v0", algorithm_name="APF expert")
    env.close()
    images = np.concatenate([e.observations[:-1] for e in dataset.iterate_episodes()])
    labels = np.concatenate([e.actions for e in dataset.iterate_episodes()])
    cfg = tiny_config(tmp_path / "run", demos="user/collected-v0", beta_base=1.0, beta_schedule="constant")
    run_dagger(TASK, cfg)
    first = shards_of(cfg)[0]
    assert len(images) > 25 and np.array_equal(first["images"], images)
    np.testing.assert_array_equal(first["actions"], labels)


def test_a_foreign_truncated_or_missing_dataset_is_refused_in_one_line_with_nothing_written(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    apf_dataset("user/apf-v0", episodes=2, steps=10)
    run = tmp_path / "run"

    def refused(demos, message):
        flags = ["--demos", demos, "--models-dir", run / "m", "--data-dir", run / "d", "--beta-base", "1"]
        result = run_main("path2d.dagger_path2d", *flags, "--iterations", "1")
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr
        assert not run.exists()

    refused("user/apf-v0", "a dataset of observations")  # 32-pixel images, the task's default is 64
    refused("user/nothing-v0", "no Minari dataset user/nothing-v0")
    apf_dataset("user/apf64-v0", episodes=2, steps=10, image_size=64)  # the task's own images
    data = next((root / "user" / "apf64-v0" / "data").glob("*.hdf5"))
    data.write_bytes(data.read_bytes()[: os.path.getsize(data) // 2])
    refused("user/apf64-v0", "apf64-v0")


def test_an_export_that_cannot_be_made_is_one_line_and_leaves_nothing(runs, tmp_path):
    cfg = runs["path2d"]
    root = tmp_path / "root"

    def refused(*args, message):
        result = run_main("common.export", *args)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr

    refused(cfg.data_dir, "--minari", "no version", "--minari-root", root, message="Malformed dataset ID")
    refused(tmp_path, "--minari", "user/set-v0", "--minari-root", root, message="no run manifest found")
    assert not (root / "user").exists()
    assert run_main("common.export", cfg.data_dir, "--minari", "user/set-v0", "--minari-root", root).returncode == 0
    refused(cfg.data_dir, "--minari", "user/set-v0", "--minari-root", root, message="exists; choose another id")
    assert sorted(p.name for p in root.iterdir()) == ["user"], "no staging folder is left behind"
