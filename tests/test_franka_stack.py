"""The stack variant: its starts, its tower criterion, its expert, and a tiny DAgger run that resumes exactly."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from entry import run_main

from common.checkpoint import load_checkpoint
from common.cli import parse_config
from franka_pick.demo_expert import Config as DemoConfig
from franka_pick.scene import OBJECT_SIZE
from franka_pick.stack import (
    LEVEL_TOLERANCE,
    MAX_STEPS,
    MIN_CUBE_SPACING,
    MIN_START_BEHIND_GOAL,
    ORDERS,
    STACK_TOLERANCE,
    STACK_VIEWS,
    VIEWS,
    FrankaStackEnv,
    level_height,
    next_move,
    tower_height,
)
from franka_pick.task import TASK, make_env

ROOT = Path(__file__).resolve().parents[1]
GOAL = np.array([0.2, 0.0, OBJECT_SIZE / 2])
RADIUS = 0.05


def _tower(*offsets):
    """Cubes stacked in order on the goal, each moved (dx, dy, dz) from its exact place."""
    return np.array([[GOAL[0] + dx, GOAL[1] + dy, level_height(k) + dz] for k, (dx, dy, dz) in enumerate(offsets)])


def test_a_tower_counts_the_cubes_stacked_in_order_and_nothing_else():
    assert tower_height(_tower((0, 0, 0), (0.004, 0, 0), (0.008, 0, 0)), GOAL, RADIUS) == 3
    # Cube 0 anywhere on the square; each next within a third of a cube of the one below.
    assert tower_height(_tower((0.04, 0, 0), (0.04 + STACK_TOLERANCE * 0.9, 0, 0)), GOAL, RADIUS) == 2
    assert tower_height(_tower((0, 0, 0), (STACK_TOLERANCE * 1.1, 0, 0)), GOAL, RADIUS) == 1
    # A pile: cube 2 on cube 1 beside the tower, or cubes in the wrong order.
    pile = _tower((0, 0, 0), (0.08, 0, -OBJECT_SIZE), (0.08, 0, -OBJECT_SIZE))
    assert tower_height(pile, GOAL, RADIUS) == 1
    wrong_order = _tower((0, 0, 0), (0, 0, 0), (0, 0, 0))[[1, 0, 2]]
    assert tower_height(wrong_order, GOAL, RADIUS) == 0
    # Toppled: the top cube lies on the table beside, or tipped onto an edge on top.
    assert tower_height(_tower((0, 0, 0), (0.05, 0, -OBJECT_SIZE)), GOAL, RADIUS) == 1
    assert tower_height(_tower((0, 0, 0), (0, 0, LEVEL_TOLERANCE * 1.5)), GOAL, RADIUS) == 1
    # Off the square: no tower at all.
    assert tower_height(_tower((0.06, 0, 0), (0.06, 0, 0)), GOAL, RADIUS) == 0

    # Under --order nearest any cube may stand at any level, but a pile is still no tower.
    assert tower_height(wrong_order, GOAL, RADIUS, "nearest") == 3
    assert tower_height(pile, GOAL, RADIUS, "nearest") == 1


def test_under_the_nearest_order_the_loose_cube_nearest_the_fingers_goes_next_and_a_blocking_one_first():
    starts = np.array([[0.0, -0.1, 0.02], [0.0, 0.0, 0.02], [0.0, 0.1, 0.02]])
    for k in range(3):
        assert next_move(starts, starts, GOAL, RADIUS, None, "nearest", starts[k] + [0, 0, 0.1]).cube == k
    # Cube 2 at the square's edge, in the way, is the next one wherever the fingers are, and goes to the
    # centre; a held cube stays the one moved and never goes back to its start.
    blocked = starts.copy()
    blocked[2] = [GOAL[0] + RADIUS * 1.1, 0.0, 0.02]
    move = next_move(blocked, starts, GOAL, RADIUS, None, "nearest", starts[0])
    assert move.cube == 2 and not move.clearing and np.allclose(move.target, [*GOAL[:2], level_height(0)])
    move = next_move(starts, starts, GOAL, RADIUS, 1, "nearest", starts[0])
    assert move.cube == 1 and not move.clearing
    # On a tower of cube 2 under cube 0, cube 1 goes on cube 0.
    bottom, top = _tower((0, 0, 0), (0, 0, 0))
    cubes = np.array([top, starts[1], bottom])
    move = next_move(cubes, starts, GOAL, RADIUS, None, "nearest", GOAL)
    assert move.cube == 1 and np.allclose(move.target, [*cubes[0][:2], level_height(2)])


def test_the_cube_to_move_is_the_held_one_then_whatever_blocks_the_spot_then_the_next():
    starts = np.array([[0.0, -0.1, 0.02], [0.0, 0.0, 0.02], [0.0, 0.1, 0.02]])
    loose = starts.copy()
    assert next_move(loose, starts, GOAL, RADIUS, held=None).cube == 0
    # Cube 1 knocked onto the square: it is cleared back to its start before cube 0 goes there.
    blocked = loose.copy()
    blocked[1] = [0.21, 0.01, 0.02]
    move = next_move(blocked, starts, GOAL, RADIUS, held=None)
    assert move.cube == 1 and move.clearing and np.allclose(move.target, starts[1])
    # A cube held out of turn goes back; the next one, or the one just put on top, goes on the tower.
    assert next_move(loose, starts, GOAL, RADIUS, held=2).clearing
    built = _tower((0, 0, 0), (0, 0, 0))
    cubes = np.vstack([built, starts[2]])
    assert next_move(cubes, starts, GOAL, RADIUS, held=1).cube == 1
    move = next_move(cubes, starts, GOAL, RADIUS, held=None)
    assert move.cube == 2 and np.allclose(move.target, [*built[1][:2], level_height(2)])


def test_starts_are_seeded_apart_and_off_the_square():
    env = make_env(variant="stack", cubes=3, image_size=16)
    try:
        seen = []
        for seed in range(60):
            _, info = env.reset(seed=seed)
            cubes = info["cubes"]
            seen.append(cubes)
            gaps = [np.linalg.norm(cubes[i, :2] - cubes[j, :2]) for i in range(3) for j in range(i)]
            assert min(gaps) >= MIN_CUBE_SPACING
            assert np.all(cubes[:, 0] <= GOAL[0] - MIN_START_BEHIND_GOAL) and info["stacked"] == 0
        _, again = env.reset(seed=7)
        np.testing.assert_array_equal(again["cubes"], seen[7])
    finally:
        env.close()


def _play(env, expert, seed):
    _, info = env.reset(seed=seed)
    for _ in range(env.max_steps):
        _, _, terminated, truncated, info = env.step(expert(info))
        if terminated or truncated:
            return terminated, info
    raise AssertionError("the episode should end by its limit")


def test_a_tower_still_in_the_fingers_is_no_success():
    env = make_env(variant="stack", cubes=1, image_size=16)
    expert = TASK.make_expert(env)
    try:
        _, info = env.reset(seed=0)
        held_on_the_square = 0
        for _ in range(env.max_steps):
            _, _, terminated, _, info = env.step(expert(info))
            if info["stacked"] == 1 and info["grasp"]:
                held_on_the_square += 1
                assert not info["placed"] and not terminated
            if terminated:
                break
        assert held_on_the_square and terminated and not info["grasp"] and info["fingers"] > OBJECT_SIZE
    finally:
        env.close()


def test_the_hand_camera_follows_the_fingers_and_sees_the_cube_between_them():
    env = make_env(variant="stack", cubes=1, image_size=32)
    expert = TASK.make_expert(env)
    wrist = STACK_VIEWS.index("wrist")
    try:
        obs, info = env.reset(seed=0)
        assert obs.shape == (VIEWS, 32, 32)
        cube = env.sim._bodies_idx["cube_0"]
        below_at_start = env.camera_image(32, "wrist", bodies=True)[1][16, 16]
        images = [obs]
        while not info["grasp"]:
            obs, _, _, truncated, info = env.step(expert(info))
            images.append(obs)
            assert not truncated
        # High over the table at the start, the hand sees no cube below it; holding it, the cube
        # fills the middle of its image, which has changed far more than the fixed cameras' have.
        below_at_grasp = env.camera_image(32, "wrist", bodies=True)[1][16, 16]
        assert below_at_start != cube and below_at_grasp == cube
        change = np.abs(images[-1].astype(int) - images[0].astype(int)).mean(axis=(1, 2))
        assert change[wrist] > 2 * max(np.delete(change, wrist))
    finally:
        env.close()


@pytest.mark.parametrize(
    "cubes, order",
    [(1, "shade"), *(pytest.param(n, order, marks=pytest.mark.slow) for n in (2, 3) for order in ORDERS)],
)
def test_the_expert_builds_the_tower(cubes, order):
    env = make_env(variant="stack", cubes=cubes, order=order, image_size=16)
    expert = TASK.make_expert(env)
    try:
        for seed in range(2):
            success, info = _play(env, expert, seed)
            assert success and info["stacked"] == cubes
            assert tower_height(info["cubes"], GOAL, RADIUS, order) == cubes
    finally:
        env.close()
    assert env.max_steps == MAX_STEPS[cubes]


@pytest.mark.slow
@pytest.mark.parametrize("order", ORDERS)
def test_the_expert_rebuilds_a_toppled_tower(order):
    env = make_env(variant="stack", cubes=2, order=order, image_size=16)
    expert = TASK.make_expert(env)
    try:
        _, info = env.reset(seed=3)
        toppled = False
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(expert(info))
            if info["stacked"] == 2 and not info["grasp"] and not toppled:
                # Knock the top cube off the tower, onto the table beside it.
                lowest, highest = info["tower"]
                bottom = info["cubes"][lowest]
                body = env.sim._bodies_idx[f"cube_{highest}"]
                beside = [bottom[0] - 0.01, bottom[1] + 0.08, level_height(0)]
                env.sim.physics_client.resetBasePositionAndOrientation(body, beside, [0, 0, 0, 1])
                toppled = True
            if terminated or truncated:
                break
        assert toppled and terminated and info["stacked"] == 2
    finally:
        env.close()


def test_the_demonstrations_take_the_stack_variant_without_its_training_preset():
    config = parse_config(DemoConfig, "", ["--variant", "stack", "--order", "nearest", "--stack-align", "0.01"])
    assert (config.variant, config.cubes, config.order) == ("stack", 3, "nearest")
    assert not hasattr(config, "iterations")
    expert = TASK.make_expert(make_env(**config.env_kwargs()), **config.expert_kwargs())
    assert (expert.stack.place_align_tolerance, expert.stack.place_tolerance) == (0.01, 0.008)


def test_cubes_without_the_stack_variant_and_a_criterion_under_it_are_refused():
    assert isinstance(make_env(variant="stack", cubes=1, image_size=16), FrankaStackEnv)
    with pytest.raises(ValueError, match="cubes, order: for the stack variant, not 'pick'"):
        make_env(variant="pick", cubes=2, order="shade")
    with pytest.raises(ValueError, match="cubes must be in"):
        make_env(variant="stack", cubes=4)
    for args, message in (
        (["--cubes", "2"], "--cubes is for --variant stack"),
        (["--order", "nearest"], "--order is for --variant stack"),
        (["--stack-release", "0.01"], "--stack-release is for --variant stack"),
        (["--second-camera", "tower"], "--second-camera is for --variant stack"),
        (["--variant", "stack", "--stack-align", "0.02"], "--stack-align must be in"),
        (["--variant", "stack", "--success", "placed"], "--success has no effect with --variant stack"),
        (["--variant", "stack", "--cubes", "0"], "--cubes must be in [1, 3]"),
    ):
        out = run_main("franka_pick.dagger_franka", *args, "--models-dir", "/nonexistent/m")
        assert out.returncode == 2 and message in out.stderr, out.stderr


STACK_FLAGS = ["--variant", "stack", "--cubes", "2", "--image-size", "32", "--steps-per-iter", "40"]
STACK_FLAGS += ["--train-steps", "5", "--batch-size", "16", "--val-episodes", "1", "--num-envs", "0", "--device", "cpu"]


@pytest.mark.slow
def test_a_killed_stack_run_resumes_to_the_uninterrupted_result(tmp_path):
    def dirs(name):
        return ["--models-dir", str(tmp_path / name / "m"), "--data-dir", str(tmp_path / name / "d")]

    out = run_main("franka_pick.dagger_franka", *STACK_FLAGS, "--iterations", 3, *dirs("whole"))
    assert out.returncode == 0, out.stderr
    command = [sys.executable, "-m", "franka_pick.dagger_franka", *STACK_FLAGS, "--iterations", "3", "--verbose"]
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([*command, *dirs("killed")], cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        if line.strip() == "iteration 3: collect":
            proc.send_signal(signal.SIGKILL)
            break
    assert proc.wait(timeout=120) == -signal.SIGKILL
    out = run_main("franka_pick.dagger_franka", *STACK_FLAGS, "--iterations", 3, *dirs("killed"), "--resume")
    assert out.returncode == 0 and "resuming after iteration 2" in out.stdout, out.stderr
    for name in ("iter_001.pkl", "iter_002.pkl", "iter_003.pkl"):
        assert (tmp_path / "whole/d" / name).read_bytes() == (tmp_path / "killed/d" / name).read_bytes()
    whole = load_checkpoint(tmp_path / "whole/m/model_3.pth", "franka_pick")
    resumed = load_checkpoint(tmp_path / "killed/m/model_3.pth", "franka_pick")
    assert whole["env"]["variant"] == "stack" and whole["env"]["cubes"] == 2
    assert all(torch.equal(whole["state_dict"][k], resumed["state_dict"][k]) for k in whole["state_dict"])


def test_the_tower_camera_changes_the_second_view_alone():
    images = {}
    for camera in ("beyond", "tower"):
        env = make_env(variant="stack", cubes=2, second_camera=camera, image_size=16)
        images[camera], _ = env.reset(seed=0)
        env.close()
    same = [np.array_equal(a, b) for a, b in zip(images["beyond"], images["tower"], strict=True)]
    assert same == [view != "second" for view in STACK_VIEWS]
