"""Replay a trained path2d policy, acting from images only.

    python -m path2d.replay models/path2d/pretrained.pth --episodes 15 --seed 0 --plot errors.png
"""

from __future__ import annotations

from dataclasses import dataclass

from common.checkpoint import CheckpointError, load_checkpoint
from common.cli import arg, guarded, parse_config
from common.dagger import resolve_device
from common.replay import EpisodesConfig, play
from common.rollout import policy_actor
from path2d.task import TASK


@dataclass
class Config(EpisodesConfig):
    """Replay a checkpoint."""

    model: str = arg("", "checkpoint file (model_N.pth, best.pth, pretrained.pth)", positional=True)


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog="python -m path2d.replay")
    ckpt = load_checkpoint(cfg.model, TASK.name)
    device = resolve_device(cfg.device)
    try:
        policy = TASK.make_policy(**ckpt["policy"])
        policy.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, RuntimeError) as e:
        reason = str(e).splitlines()[0][:120]
        raise CheckpointError(f"{cfg.model}: weights do not fit the policy it describes ({reason})") from None
    policy.to(device)
    play(TASK, ckpt["env"], lambda env: policy_actor(policy, device), cfg, label=cfg.model, threshold=10.0)


if __name__ == "__main__":
    guarded(main, (CheckpointError, ValueError, OSError))
