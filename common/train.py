"""Supervised training of the policy on D: MSE to the expert's actions, Adam."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
from torch import nn

from common.cli import progress_bar
from common.dataset import AggregatedDataset
from common.settings import PRECISIONS

VALIDATION_EVERY = 10  # sample k of D is held out for validation when k % 10 == 0


def validation_mask(n: int) -> np.ndarray:
    """Which of D's first n samples are held out. Fixed by index, so a sample never changes side as D grows."""
    return np.arange(n) % VALIDATION_EVERY == 0


def mse(
    model: nn.Module, dataset: AggregatedDataset, indices: np.ndarray, device: torch.device, batch_size: int = 128
) -> float:
    """Mean squared error of `model` on samples `indices` of `dataset`, in batches, without gradients."""
    if len(indices) == 0:
        return float("nan")
    model.eval()
    total = 0.0
    with torch.no_grad():
        for start in range(0, len(indices), batch_size):
            images, actions = dataset.gather(indices[start : start + batch_size])
            pred = model(torch.from_numpy(images).to(device))
            total += float(((pred - torch.from_numpy(actions).to(device)) ** 2).sum())
    return total / (len(indices) * dataset.action_dim)


def trainable(policy: nn.Module, device: torch.device, lr: float, precision: str) -> torch.optim.Adam:
    """Make `policy` ready to train in `precision`, in place, and return its Adam optimizer.

    It moves to `device`, and for bf16 to channels-last, with a fused Adam (see PRECISIONS).
    """
    _check_precision(precision)
    policy.to(device)
    if precision == "bf16":
        policy.to(memory_format=torch.channels_last)
        return torch.optim.Adam(policy.parameters(), lr=lr, fused=True)
    return torch.optim.Adam(policy.parameters(), lr=lr)


def _check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def _split(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The indices of D's first n samples that train, and of those held out (validation_mask)."""
    held_out = validation_mask(n)
    if held_out.all():
        raise ValueError("the dataset has no training samples")
    return np.flatnonzero(~held_out), np.flatnonzero(held_out)


def _adam_step(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    device: torch.device,
    bf16: bool,
) -> float:
    """One Adam step on the minibatch (x, y), in bfloat16 autocast with `bf16`; its loss."""
    x = x.to(device, memory_format=torch.channels_last) if bf16 else x.to(device)
    with torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext():
        pred = model(x)
    loss = nn.functional.mse_loss(pred.float(), y.to(device))
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return loss.item()


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """Translate each image by its own random offset of up to `pad` pixels, edges repeated.

    The expert's action depends on where things are relative to each other, which a shift of the
    whole image keeps, so the policy cannot learn it from absolute pixel positions alone: with a
    few dozen distinct starts per run it otherwise memorises them.

    Args:
        images: (B, C, H, W) uint8 or float.
        pad: largest shift, pixels, in each direction.
        generator: source of the offsets.

    Returns:
        (B, C, H, W) float32 images with the same pixel values, shifted.
    """
    n, c, h, w = images.shape
    padded = nn.functional.pad(images.float(), (pad, pad, pad, pad), mode="replicate")
    dx, dy = torch.randint(0, 2 * pad + 1, (2, n), generator=generator)
    rows = (dy[:, None] + torch.arange(h))[:, None, :, None]
    cols = (dx[:, None] + torch.arange(w))[:, None, None, :]
    return padded[torch.arange(n)[:, None, None, None], torch.arange(c)[None, :, None, None], rows, cols]


def train_policy(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    dataset: AggregatedDataset,
    *,
    steps: int,
    batch_size: int,
    generator: torch.Generator,
    device: torch.device,
    progress: bool = True,
    shift: int = 0,
    precision: str = "fp32",
) -> dict[str, float]:
    """Take `steps` Adam steps on random minibatches of D's training split.

    Args:
        model: the policy, trained in place.
        optimizer: its optimizer (kept across iterations for a warm start).
        dataset: D: uint8 images and the expert's float32 labels.
        steps: number of gradient steps.
        batch_size: minibatch size.
        generator: source of the minibatch indices (seeded, for reproducible runs).
        device: where to train.
        progress: show a progress bar (on a terminal only).
        shift: if > 0, each training image is translated by up to this many pixels (random_shift).
        precision: "fp32" or "bf16" (PRECISIONS); a bf16 policy comes from `trainable`.

    Returns:
        {"train_loss": mean loss of the last quarter of steps, "val_loss": MSE on D's held-out split,
        "steps": the steps taken}.
    """
    train_idx, val_idx = _split(len(dataset))
    _check_precision(precision)
    bf16, running = precision == "bf16", []
    model.train()
    for _ in progress_bar(range(1, steps + 1), desc="train", leave=False, enabled=progress):
        pick = torch.randint(len(train_idx), (min(batch_size, len(train_idx)),), generator=generator)
        images, actions = dataset.gather(train_idx[pick.numpy()])
        x = torch.from_numpy(images)
        if shift > 0:
            x = random_shift(x, shift, generator)
        running.append(_adam_step(model, optimizer, x, torch.from_numpy(actions), device, bf16))
        if not math.isfinite(running[-1]):
            raise FloatingPointError(f"the training loss became {running[-1]} at step {len(running)}; stopped")
    # Report the loss of the last quarter of steps: the start of a warm-started run is stale.
    tail = running[-max(1, len(running) // 4) :] if running else [float("nan")]
    return {"train_loss": float(np.mean(tail)), "val_loss": mse(model, dataset, val_idx, device), "steps": len(running)}
