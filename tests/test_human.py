"""A person as the expert, played by scripts posting key events through SDL's dummy driver."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tiny_run import tiny_config

import common.collection as collection
from common.collection import collect
from common.dagger import run_dagger
from common.human import PANEL_WIDTH, WINDOW_SIDE, PersonGate, ScriptedPerson, TeachingWindow, open_window
from franka_pick import task as franka
from path2d.env import Path2DEnv
from path2d.task import TASK, TEACHING

ROOT = Path(__file__).resolve().parents[1]


class KeyScript:
    """Holds space and the right arrow during the steps in `held`; presses Esc at step `quit_at`."""

    def __init__(self, held, quit_at=None):
        self.held, self.quit_at, self.down = set(held), quit_at, False

    def begin(self):
        self.down = False

    def __call__(self, window, info):
        pg = window.pygame
        step = window.steps
        if step == self.quit_at:
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_ESCAPE))
        want = step in self.held
        for key in (pg.K_SPACE, pg.K_RIGHT) if want != self.down else ():
            pg.event.post(pg.event.Event(pg.KEYDOWN if want else pg.KEYUP, key=key))
        self.down = want


def _taught(script, steps):
    """Collect `steps` labels in a window that `script` types into, with a student that drives up."""
    window = TeachingWindow(Path2DEnv(image_size=32, render_mode="rgb_array"), TEACHING, fps=0)
    window.before_step = script

    def student(obs, info):
        return np.array([0.0, -1.0], np.float32)

    try:
        return collect(
            window,
            window.label,
            student,
            beta=0.0,
            mixing="blend",
            steps=steps,
            rng=np.random.default_rng(0),
            gate=PersonGate(window),
        )
    finally:
        window.close()


def test_the_person_acts_and_labels_exactly_while_holding_the_takeover_key():
    run = _taught(KeyScript([*range(3, 8), *range(15, 19)]), steps=9)
    assert run.takeovers == 2 and run.env_steps == 19 and not run.stopped
    np.testing.assert_array_equal(run.labels, np.tile([4.0, 0.0], (9, 1)))  # full speed to the right
    assert run.expert_share == pytest.approx(9 / 19)


def test_a_quit_ends_the_collection_and_keeps_what_was_labelled():
    run = _taught(KeyScript(range(2, 5), quit_at=10), steps=50)
    assert run.stopped and len(run.images) == 3 and run.takeovers == 1


@pytest.mark.slow  # whole runs
def test_a_run_taught_by_a_quitting_person_saves_the_iteration_and_resumes(tmp_path, monkeypatch):
    def scripted(quit_after):
        def make(*args, **kwargs):
            window = open_window(*args, **kwargs)
            window.before_step = ScriptedPerson(TASK.make_expert(window.env), quit_after=quit_after)
            return window

        return make

    settings = dict(expert="human", beta_schedule="constant", beta_base=0.0, fps=0.0, iterations=3)
    monkeypatch.setattr(collection, "open_window", scripted(quit_after=60))  # in the second iteration
    rows = run_dagger(TASK, tiny_config(tmp_path, **settings))
    assert [r["iteration"] for r in rows] == [1, 2]
    assert rows[0]["samples_added"] == 40 and 0 < rows[1]["samples_added"] < 40, "what was labelled is kept"
    monkeypatch.setattr(collection, "open_window", scripted(quit_after=0))
    rows = run_dagger(TASK, tiny_config(tmp_path, resume=True, **settings))
    assert [r["iteration"] for r in rows] == [1, 2, 3] and rows[2]["samples_added"] == 40
    assert all(r["takeovers"] > 0 for r in rows)
    manifest = json.loads((tmp_path / "models" / "run.json").read_text())
    assert manifest["config"]["expert"] == "human" and manifest["completed_iterations"] == 3


@pytest.mark.slow  # whole runs
def test_without_a_display_human_teaching_ends_with_one_line_and_writes_nothing(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    command = [
        sys.executable,
        "-m",
        "path2d.dagger_path2d",
        "--expert",
        "human",
        "--beta-schedule",
        "constant",
        "--beta-base",
        "0",
        "--models-dir",
        str(tmp_path / "m"),
        "--data-dir",
        str(tmp_path / "d"),
    ]
    out = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "--expert human" in out.stderr
    assert "display" in out.stderr and not any(tmp_path.iterdir())


def test_the_franka_keys_nearest_an_action_steer_along_it():
    controls = franka.Controls()
    for action in ([1.0, 0.0, -0.5, -1.0], [0.0, -0.7, 0.7, 1.0], [-0.6, 0.6, 0.0, -1.0]):
        action = np.array(action)
        hold, press = franka.keys_for(action, controls, np.ones(4))
        controls.held, controls.toggled = hold, controls.toggled ^ press
        steered = franka.steer(controls, {}, np.ones(4))
        assert np.dot(steered[:3], action[:3]) > 0.5 * np.linalg.norm(action[:3])
        assert np.sign(steered[3]) == np.sign(action[3])


def test_the_window_shows_every_image_the_policy_sees():
    env = franka.make_env(variant="stack", cubes=1, image_size=16, render_mode="rgb_array", render_size=32)
    window = TeachingWindow(env, franka.TEACHING, fps=0)
    try:
        window.obs = np.stack([np.full((16, 16), 60 * (k + 1), np.uint8) for k in range(3)])
        window._draw()
        pixels = window.pygame.surfarray.pixels3d(window.screen)
        side = PANEL_WIDTH - 32
        shown = [int(pixels[WINDOW_SIDE + 16 + side * (2 * k + 1) // 6, 16 + side // 6, 0]) for k in range(3)]
        del pixels  # the surface stays locked while its pixel array lives
        assert shown == [60, 120, 180]
    finally:
        window.close()


class QuitAtIteration(ScriptedPerson):
    """The scripted person, who presses Esc at the first step of one iteration, before any label."""

    def __init__(self, expert, iteration):
        super().__init__(expert)
        self.quit_iteration = iteration

    def __call__(self, window, info):
        if window.iteration == self.quit_iteration:
            pg = window.pygame
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_ESCAPE))
            return
        super().__call__(window, info)


def _scripted_window(monkeypatch, script):
    def make(*args, **kwargs):
        window = open_window(*args, **kwargs)
        window.before_step = script(TASK.make_expert(window.env))
        return window

    monkeypatch.setattr(collection, "open_window", make)


SCRIPTED = dict(expert="scripted", beta_schedule="constant", beta_base=0.0, fps=0.0, iterations=3)


@pytest.mark.slow  # whole runs
def test_a_resumed_scripted_run_repeats_the_uninterrupted_one(tmp_path):
    whole = run_dagger(TASK, tiny_config(tmp_path / "whole", **SCRIPTED))
    run_dagger(TASK, tiny_config(tmp_path / "parts", **SCRIPTED), stop_after=2)
    parts = run_dagger(TASK, tiny_config(tmp_path / "parts", resume=True, **SCRIPTED))
    for i in (1, 2, 3):
        name = f"data/iter_{i:03d}.pkl"
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "parts" / name).read_bytes(), name
    assert [r["takeovers"] for r in whole] == [r["takeovers"] for r in parts]


@pytest.mark.slow  # whole runs
def test_a_quit_before_any_label_keeps_the_iteration_validating_in_env_processes(tmp_path, monkeypatch):
    _scripted_window(monkeypatch, lambda expert: QuitAtIteration(expert, 3))
    rows = run_dagger(TASK, tiny_config(tmp_path, num_envs=2, **(SCRIPTED | {"expert": "human"})))
    assert [r["iteration"] for r in rows] == [1, 2], "iteration 2 validated beside iteration 3 and is saved"
    assert json.loads((tmp_path / "models" / "run.json").read_text())["completed_iterations"] == 2
