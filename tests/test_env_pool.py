"""Episodes played in several env processes give exactly the results of one env."""

import json

import pytest
import torch
from tiny_run import tiny_config

from common import dagger
from common.checkpoint import load_checkpoint
from common.dagger import run_dagger
from common.env_pool import EnvPool
from common.rollout import evaluate, expert_actor, policy_actor
from common.train import train_policy
from path2d.task import TASK as PATH2D

pytestmark = pytest.mark.slow  # starts env processes


def test_pool_episodes_equal_serial_episodes():
    num_envs = 3  # 5 episodes over 3 processes: some processes play two
    env_kwargs = {"image_size": 32, "layout_mode": "random"}
    env = PATH2D.make_env(**env_kwargs)
    policy = PATH2D.make_policy(image_size=32)  # an untrained policy: long, varied episodes
    seeds = range(20, 25)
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


def test_a_run_that_validates_in_env_processes_equals_the_run_that_validates_in_its_own_env(tmp_path):
    # Iteration i validates in the env processes while i + 1 trains, and is saved after it.
    def run(num_envs):
        run_dir = tmp_path / f"{num_envs}"
        return run_dagger(PATH2D, tiny_config(run_dir, iterations=3, val_episodes=5, num_envs=num_envs)), run_dir

    def untimed(rows):
        return [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in rows]

    serial, here = run(0)  # in the run's own env
    assert len({row["val_success_rate"] for row in serial}) > 1  # the validations tell the policies apart
    for rows, there in (run(1), run(2)):
        assert untimed(rows) == untimed(serial)
        for name in ("iter_001.pkl", "iter_002.pkl", "iter_003.pkl"):
            assert (here / "data" / name).read_bytes() == (there / "data" / name).read_bytes()
        for name in ("model_1.pth", "model_2.pth", "model_3.pth", "best.pth", "optimizer.pth"):
            a, b = (load_checkpoint(d / "models" / name, "path2d") for d in (here, there))
            assert a.get("iteration") == b.get("iteration"), name
            for key in ("state_dict", "optimizer"):
                if key in a:
                    assert _equal(a[key], b[key]), (name, key)


def _equal(a, b):
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@pytest.mark.parametrize("num_envs", [0, 1])
def test_an_error_in_training_keeps_the_iteration_before_it_whatever_the_env_processes(tmp_path, monkeypatch, num_envs):
    calls = []

    def fail_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise FloatingPointError("the training loss became nan")
        return train_policy(*args, **kwargs)

    monkeypatch.setattr(dagger, "train_policy", fail_the_third)
    with pytest.raises(FloatingPointError):
        run_dagger(PATH2D, tiny_config(tmp_path, iterations=3, val_episodes=5, num_envs=num_envs))
    manifest = json.loads((tmp_path / "models" / "run.json").read_text())
    assert manifest["completed_iterations"] == 2
    assert len((tmp_path / "models" / "metrics.jsonl").read_text().splitlines()) == 2
