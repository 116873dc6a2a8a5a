"""A task is its folder: a third one, written as the README's "Adding a task" says and registered nowhere, runs."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # trains and benchmarks the new task in subprocesses
ROOT = Path(__file__).resolve().parents[1]

# A 1-D reach from images: a bright column (the robot) moves along a row towards a grey one (the
# goal); the expert is a proportional controller.
FILES = {
    "__init__.py": "",
    "env.py": """
        import gymnasium as gym
        import numpy as np


        class ReachEnv(gym.Env):
            metadata = {"render_modes": ["rgb_array"]}

            def __init__(self, image_size: int = 16, render_mode: str | None = None) -> None:
                self.image_size, self.render_mode = image_size, render_mode
                self.observation_space = gym.spaces.Box(0, 255, (1, image_size, image_size), np.uint8)
                self.action_space = gym.spaces.Box(-0.1, 0.1, (1,), np.float32)

            def _look(self):
                image = np.zeros((1, self.image_size, self.image_size), np.uint8)
                image[0, :, round(self.goal * (self.image_size - 1))] = 128
                image[0, :, round(self.x * (self.image_size - 1))] = 255
                info = {"x": self.x, "goal": self.goal, "distance": abs(self.goal - self.x)}
                return image, info | {"success": info["distance"] < 0.05}

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                x, goal = self.np_random.uniform(0, 1, 2)
                self.x, self.goal, self.steps = float(x), float(goal), 0
                return self._look()

            def step(self, action):
                self.steps += 1
                self.x = float(np.clip(self.x + np.clip(action[0], -0.1, 0.1), 0, 1))
                image, info = self._look()
                return image, float(-info["distance"]), info["success"], self.steps >= 30, info

            def render(self):
                return np.repeat(self._look()[0][0][:, :, None], 3, axis=2)
    """,
    "expert.py": """
        import numpy as np


        class ProportionalExpert:
            def __init__(self, gain: float = 0.5) -> None:
                self.gain = gain

            def __call__(self, info):
                return np.clip([self.gain * (info["goal"] - info["x"])], -0.1, 0.1)
    """,
    "model.py": """
        from common.model import ImagePolicy


        def build_policy(image_size: int = 16) -> ImagePolicy:
            return ImagePolicy(in_channels=1, image_size=image_size, action_dim=1, action_scale=0.1)
    """,
    "task.py": """
        from common.task import Task
        from reach.env import ReachEnv
        from reach.expert import ProportionalExpert
        from reach.model import build_policy

        TASK = Task(
            name="reach",
            make_env=ReachEnv,
            make_expert=lambda env, **kwargs: ProportionalExpert(**kwargs),
            make_policy=build_policy,
            final_error=lambda info: info["distance"],
            error_series=lambda info: {"distance to goal": info["distance"]},
            success_distance=0.05,
            training="reach.dagger_reach",
        )
    """,
    "dagger_reach.py": '''
        from dataclasses import dataclass

        from common.cli import new_default
        from common.dagger import dagger_main
        from common.settings import DaggerConfig
        from reach.task import TASK


        @dataclass
        class Config(DaggerConfig):
            """DAgger on reach."""

            models_dir: str = new_default(DaggerConfig, "models_dir", "models/reach")
            data_dir: str = new_default(DaggerConfig, "data_dir", "data/reach")
            image_size: int = new_default(DaggerConfig, "image_size", 16)


        if __name__ == "__main__":
            dagger_main(TASK, Config, "DAgger on reach", prog="python -m reach.dagger_reach")
    ''',
    "replay.py": """
        from common.replay import replay_main
        from reach.task import TASK

        if __name__ == "__main__":
            replay_main(TASK, "Replay a reach checkpoint", prog="python -m reach.replay")
    """,
    "demo_expert.py": '''
        from dataclasses import dataclass

        from common.replay import DemoConfig, demo_main
        from reach.task import TASK


        @dataclass
        class Config(DemoConfig):
            """Expert demonstrations."""

            def label(self) -> str:
                return "proportional expert"

            def env_kwargs(self) -> dict:
                return {}


        if __name__ == "__main__":
            demo_main(TASK, Config, "Expert demonstrations", prog="python -m reach.demo_expert")
    ''',
}


def test_a_third_task_trains_replays_demonstrates_and_benchmarks_from_its_folder_alone(tmp_path):
    for name, text in FILES.items():
        path = tmp_path / "reach" / name
        path.parent.mkdir(exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}

    def run(*args: str) -> str:
        done = subprocess.run([sys.executable, *args], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout

    tiny = ["--iterations", "3", "--steps-per-iter", "30", "--train-steps", "10", "--val-episodes", "2"]
    trained = run("-m", "reach.dagger_reach", *tiny)
    assert "done: 3 iterations" in trained
    manifest = json.loads((tmp_path / "models" / "reach" / "run.json").read_text())
    assert manifest["task"] == "reach" and manifest["completed_iterations"] == 3
    assert "/3 successes" in run("-m", "reach.replay", "models/reach/best.pth", "--episodes", "3")
    assert "proportional expert: 3/3 successes" in run("-m", "reach.demo_expert", "--episodes", "3")
    # The sweep's one b is the default's: its run is DAgger blend's, trained once.
    quick = ["--quick", "--train-seeds", "1", "--sweep-bases", "0.9"]
    run("-m", "bench.run", *quick, "--tasks", "reach", "--out", "out", "--work-dir", "bench")
    results = json.loads((tmp_path / "out" / "results.json").read_text())["tasks"]["reach"]
    assert results["methods"]["expert"]["successes"] == 6 and len(results["methods"]["dagger_blend"]["seeds"]) == 1
    assert [point["beta_base"] for point in results["beta_sweep"]] == [0.9]
    assert len(list((tmp_path / "bench" / "reach").glob("*/models/run.json"))) == 5  # 4 methods, the retrain run
    assert results["figures"] == [
        "reach_beta_sweep.png",
        "reach_covariate_shift.png",
        "reach_labels.png",
        "reach_train_cost.png",
    ]
