"""Checkpoints: one dict with the weights and everything needed to rebuild and run them."""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from common.fileio import atomic_write_bytes
from common.task import Task

CHECKPOINT_FORMAT = "dagger-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt or belongs to another task."""


def save_checkpoint(path: str | Path, **content: Any) -> bytes:
    """Atomically write a checkpoint dict and return its bytes.

    Args:
        path: destination file.
        content: task, env, expert, policy (builder kwargs), state_dict, config, iteration, metrics.
    """
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, **content}, buffer)
    data = buffer.getvalue()
    atomic_write_bytes(path, data)
    return data


def load_checkpoint(path: str | Path, task: str) -> dict[str, Any]:
    """Read a checkpoint safely (weights_only) and check it belongs to `task`.

    Raises:
        CheckpointError: naming the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with warnings.catch_warnings():  # torch warns before it refuses a file; the refusal is the one line
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated, random or unsafe files
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint ({reason[:120]})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a checkpoint of this project (format {CHECKPOINT_FORMAT} expected)")
    if ckpt.get("task") != task:
        raise CheckpointError(f"{path}: checkpoint of task {ckpt.get('task')!r}, expected {task!r}")
    return ckpt


def load_policy(path: str | Path, task: Task) -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the policy a checkpoint of `task` describes and load its weights.

    Returns:
        (policy in eval mode on the CPU, the checkpoint dict).

    Raises:
        CheckpointError: naming the file, when it is unreadable, of another task, or its
            weights do not fit the policy its settings build (another image size, say).
    """
    ckpt = load_checkpoint(path, task.name)
    if not all(isinstance(ckpt.get(key), dict) for key in ("env", "expert", "policy", "state_dict")):
        raise CheckpointError(f"{path}: malformed checkpoint (env, expert, policy and state_dict must be dicts)")
    try:
        policy = task.make_policy(**ckpt["policy"])
        policy.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        reason = str(e).strip().splitlines()[0][:120] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: weights do not fit the policy it describes ({reason})") from None
    if not all(torch.isfinite(p).all() for p in policy.state_dict().values() if p.is_floating_point()):
        raise CheckpointError(f"{path}: weights that are not finite")
    return policy.eval(), ckpt
