"""The committed path2d policy really drives the robot to the goal from pixels."""

import json
import subprocess
import sys
from pathlib import Path

import torch

from common.checkpoint import load_checkpoint
from common.rollout import evaluate, policy_actor
from path2d.task import TASK

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "models" / "path2d" / "pretrained.pth"


def test_pretrained_succeeds_on_at_least_90_percent_of_20_seeded_episodes():
    ckpt = load_checkpoint(PRETRAINED, "path2d")
    policy = TASK.make_policy(**ckpt["policy"])
    policy.load_state_dict(ckpt["state_dict"])
    env = TASK.make_env(**ckpt["env"])
    episodes = evaluate(env, TASK, policy_actor(policy, torch.device("cpu")), range(20))
    assert sum(e.success for e in episodes) >= 18


def test_replay_script_writes_the_documented_json_plot_and_video(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "path2d.replay", str(PRETRAINED), "--episodes", "3", "--seed", "5",
         "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "e.png"), "--video", str(tmp_path / "v.gif")],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "r.json").read_text())
    keys = {"episodes", "successes", "success_rate", "final_errors", "episode_lengths", "seed", "model", "outcomes"}
    assert set(result) == keys
    assert result["episodes"] == 3 and result["seed"] == 5 and len(result["final_errors"]) == 3
    assert f"{result['successes']}/3 successes" in out.stdout
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "v.gif").read_bytes()[:3] == b"GIF"
