import sys

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from tiny_run import TINY_FLAGS

from common.checkpoint import load_checkpoint, load_policy
from common.model import FieldPolicy
from path2d import dagger_path2d
from path2d.env import Path2DEnv
from path2d.geodesic import GRID_CELL, geodesic_field
from path2d.layout import (
    BORDER,
    GOAL_CLEARANCE,
    GOAL_RADIUS,
    RANDOM_OBSTACLE_COUNT,
    RANDOM_OBSTACLE_SIZE,
    WORLD_SIZE,
    Layout,
    closest_point,
)
from path2d.task import TASK

SEEDS = range(30)


def _clearance(layout, p):
    return min(np.linalg.norm(p - closest_point(r, p)) for r in layout.solids())


@pytest.fixture(scope="module")
def worlds():
    env = Path2DEnv(layout_mode="random")
    return env, [env.reset(seed=s)[1] for s in SEEDS]


def test_random_worlds_are_valid_and_vary(worlds):
    env, infos = worlds
    for info in infos:
        layout, robot, goal = info["layout"], info["robot"], info["goal"]
        assert RANDOM_OBSTACLE_COUNT[0] <= len(layout.obstacles) <= RANDOM_OBSTACLE_COUNT[1]
        for x, y, w, h in layout.obstacles:
            assert w == h and RANDOM_OBSTACLE_SIZE[0] <= w <= RANDOM_OBSTACLE_SIZE[1]
            assert BORDER <= min(x, y) and max(x, y) + w <= WORLD_SIZE - BORDER
        assert tuple(goal) == layout.goal and np.array_equal(info["obstacles"], np.array(layout.obstacles))
        assert _clearance(layout, goal) >= GOAL_RADIUS + GOAL_CLEARANCE
        assert _clearance(layout, robot) >= env.robot_radius + env.start_clearance
        assert info["distance"] >= env.min_start_distance
        assert geodesic_field(layout, env.robot_radius, GRID_CELL).reaches(robot)
    counts = {len(info["layout"].obstacles) for info in infos}
    sides = [w for info in infos for _, _, w, _ in info["layout"].obstacles]
    assert counts == set(range(RANDOM_OBSTACLE_COUNT[0], RANDOM_OBSTACLE_COUNT[1] + 1))
    assert max(sides) - min(sides) > 15
    assert sum(info["layout_redraws"] for info in infos) > 0  # some draws were discarded, and counted


def test_path_check_finds_a_start_walled_off_from_the_goal():
    split = Layout(obstacles=((BORDER, 90.0, WORLD_SIZE - 2 * BORDER, 20.0),), goal=(100.0, 50.0))
    field = geodesic_field(split, 6.0, GRID_CELL)
    assert field.reaches(np.array([30.0, 30.0])) and not field.reaches(np.array([100.0, 150.0]))
    assert geodesic_field(split, 6.0, GRID_CELL) is field  # cached per layout


def test_env_redraws_a_world_whose_start_is_walled_off(monkeypatch):
    env = Path2DEnv(layout_mode="random")
    checks, reaches = [], env._reaches_goal

    def recorded(p):
        checks.append(reaches(p))
        return checks[-1]

    monkeypatch.setattr(env, "_reaches_goal", recorded)
    # Seed 15447's first world puts the start in a corner that two squares close off.
    _, info = env.reset(seed=15447)
    assert checks == [False, True] and info["layout_redraws"] >= 1
    assert geodesic_field(info["layout"], env.robot_radius, GRID_CELL).reaches(info["robot"])


def test_same_seed_same_world_and_image_other_seed_other_world():
    a, b = Path2DEnv(layout_mode="random"), Path2DEnv(layout_mode="random")
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    assert ia["layout"] == ib["layout"] and np.array_equal(ia["robot"], ib["robot"])
    np.testing.assert_array_equal(oa, ob)
    for _ in range(3):
        oa, *_ = a.step(np.array([1.0, 2.0]))
        ob, *_ = b.step(np.array([1.0, 2.0]))
    np.testing.assert_array_equal(oa, ob)
    oc, ic = a.reset(seed=8)
    assert ic["layout"] != ia["layout"] and np.abs(oc.astype(int) - ob).sum() > 0


def test_image_shows_the_drawn_squares_and_goal(worlds):
    env, _ = worlds
    obs, info = env.reset(seed=SEEDS[0])
    obs = obs[0].astype(int)
    k = env.image_size / WORLD_SIZE
    for x, y, w, h in info["layout"].obstacles:
        assert abs(obs[int((y + h / 2) * k), int((x + w / 2) * k)] - 29) <= 3  # 0.1140 * 255 for pure blue
    gx, gy = info["goal"]
    assert obs[int(gy * k), int(gx * k)] <= 3  # the goal is black


def test_fixed_layout_is_the_default_and_never_redrawn():
    env = Path2DEnv()
    _, info = env.reset(seed=0)
    assert env.layout_mode == "fixed" and info["layout"] == Layout() and info["layout_redraws"] == 0
    with pytest.raises(ValueError, match="layout_mode"):
        Path2DEnv(layout_mode="maze")


def test_random_layout_passes_gymnasium_env_checker():
    check_env(Path2DEnv(layout_mode="random"), skip_render_check=True)


def test_one_expert_follows_every_random_world(worlds):
    env, _ = worlds
    expert = TASK.make_expert(env)  # built once, as DAgger does; each state's info names its world
    outcomes = []
    for seed in SEEDS[:10]:
        _, info = env.reset(seed=seed)
        while True:
            _, _, terminated, truncated, info = env.step(expert(info))
            if terminated or truncated:
                break
        outcomes.append(info["success"])
    assert all(outcomes)


@pytest.mark.parametrize("field", [False, True], ids=["ImagePolicy", "FieldPolicy"])
def test_short_dagger_run_saves_the_random_layout_in_its_checkpoints(tmp_path, monkeypatch, field):
    models = tmp_path / "models"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "dagger_path2d",
            "--layout-mode",
            "random",
            "--iterations",
            "2",
            "--train-steps",
            "5",
            *TINY_FLAGS,
            "--models-dir",
            str(models),
            "--data-dir",
            str(tmp_path / "data"),
            *(["--policy", "field"] if field else []),
        ],
    )
    dagger_path2d.main()
    ckpt = load_checkpoint(models / "best.pth", "path2d")
    assert ckpt["env"] == {"image_size": 32, "layout_mode": "random"} and ckpt["config"]["layout_mode"] == "random"
    policy, _ = load_policy(models / "best.pth", TASK)
    assert isinstance(policy, FieldPolicy) is field
    env = TASK.make_env(**ckpt["env"])  # what replay builds from the checkpoint
    _, info = env.reset(seed=0)
    assert env.layout_mode == "random" and info["layout"] != Layout()
