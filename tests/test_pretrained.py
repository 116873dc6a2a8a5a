"""The committed policies really do their tasks from pixels, replayed through the scripts users run."""

import json
from pathlib import Path

import pytest
import torch
from entry import run_main

from common.checkpoint import load_policy
from common.model import FieldPolicy
from common.rollout import evaluate, policy_actor
from franka_pick.task import TASK as FRANKA
from path2d.task import TASK as PATH2D

pytestmark = pytest.mark.slow  # plays many episodes
ROOT = Path(__file__).resolve().parents[1]
# (task, checkpoint, episodes, least successes): seeds 0..episodes-1, held out from training.
COMMITTED = [
    (PATH2D, "models/path2d/pretrained.pth", 20, 18),
    (PATH2D, "models/path2d/pretrained_random.pth", 20, 18),
    (FRANKA, "models/franka_pick/pretrained.pth", 10, 8),
    (FRANKA, "models/franka_pick/pretrained_sort.pth", 10, 8),
    (FRANKA, "models/franka_pick/pretrained_random_goal.pth", 10, 8),
    (FRANKA, "models/franka_pick/pretrained_place.pth", 10, 8),
    (FRANKA, "models/franka_pick/pretrained_stack.pth", 10, 3),
]


@pytest.mark.parametrize(("task", "path", "episodes", "least"), COMMITTED, ids=[c[1] for c in COMMITTED])
def test_committed_policy_succeeds_on_seeded_held_out_episodes(task, path, episodes, least):
    policy, ckpt = load_policy(ROOT / path, task)
    env = task.make_env(**ckpt["env"])
    successes = sum(e.success for e in evaluate(env, task, policy_actor(policy, torch.device("cpu")), range(episodes)))
    env.close()
    assert successes >= least, f"{successes}/{episodes}"


def test_random_world_policy_is_stored_with_its_layout_and_architecture():
    policy, ckpt = load_policy(ROOT / "models/path2d/pretrained_random.pth", PATH2D)
    assert ckpt["env"]["layout_mode"] == "random" and ckpt["policy"]["field"] and isinstance(policy, FieldPolicy)


def test_random_goal_policy_is_stored_with_a_random_goal():
    _, ckpt = load_policy(ROOT / "models/franka_pick/pretrained_random_goal.pth", FRANKA)
    assert ckpt["env"]["goal_mode"] == "random" and ckpt["config"]["goal_mode"] == "random"


def test_stack_policy_is_stored_with_its_tower_and_views():
    _, ckpt = load_policy(ROOT / "models/franka_pick/pretrained_stack.pth", FRANKA)
    assert (ckpt["env"]["variant"], ckpt["env"]["cubes"], ckpt["env"]["second_camera"]) == ("stack", 3, "tower")
    assert ckpt["policy"]["in_channels"] == 3


def test_sort_policy_is_stored_with_the_sort_task():
    _, ckpt = load_policy(ROOT / "models/franka_pick/pretrained_sort.pth", FRANKA)
    assert ckpt["env"]["variant"] == "sort" and ckpt["config"]["variant"] == "sort"


@pytest.mark.parametrize("task", ["path2d", "franka_pick"])
def test_replay_script_writes_the_documented_json_plot_and_video(tmp_path, task):
    out = run_main(
        f"{task}.replay",
        f"models/{task}/pretrained.pth",
        "--episodes",
        3,
        "--seed",
        5,
        "--json",
        tmp_path / "r.json",
        "--plot",
        tmp_path / "e.png",
        "--video",
        tmp_path / "v.gif",
    )
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "r.json").read_text())
    keys = {"episodes", "successes", "success_rate", "final_errors", "episode_lengths", "seed", "model", "outcomes"}
    assert set(result) == keys
    assert result["episodes"] == 3 and result["seed"] == 5 and len(result["final_errors"]) == 3
    assert f"{result['successes']}/3 successes" in out.stdout
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "v.gif").read_bytes()[:3] == b"GIF"


def test_replay_evaluates_a_checkpoint_on_another_kind_of_world(tmp_path):
    results = {}
    for layout in ("fixed", "random"):
        json_path = tmp_path / f"{layout}.json"
        out = run_main(
            "path2d.replay",
            "models/path2d/pretrained.pth",
            "--layout-mode",
            layout,
            "--episodes",
            3,
            "--json",
            json_path,
        )
        assert out.returncode == 0, out.stderr
        results[layout] = json.loads(json_path.read_text())
    fixed = run_main("path2d.replay", "models/path2d/pretrained.pth", "--episodes", 3)
    assert f"{results['fixed']['successes']}/3 successes" in fixed.stdout  # the checkpoint's own world
    assert results["fixed"]["final_errors"] != results["random"]["final_errors"]


def test_place_policy_is_stored_with_the_placed_criterion():
    _, ckpt = load_policy(ROOT / "models/franka_pick/pretrained_place.pth", FRANKA)
    assert ckpt["env"]["success"] == "placed" and ckpt["config"]["success"] == "placed"
