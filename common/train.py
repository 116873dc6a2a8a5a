"""Supervised training of the policy on D: MSE to the expert's actions, Adam."""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

VALIDATION_EVERY = 10  # sample k of D is held out for validation when k % 10 == 0


def validation_mask(n: int) -> np.ndarray:
    """Which of D's first n samples are held out. Fixed by index, so a sample never changes side as D grows."""
    return np.arange(n) % VALIDATION_EVERY == 0


def mse(model: nn.Module, images: torch.Tensor, actions: torch.Tensor, batch_size: int = 128) -> float:
    """Mean squared error of `model` on (images, actions), evaluated in batches without gradients."""
    if len(images) == 0:
        return float("nan")
    model.eval()
    total = 0.0
    with torch.no_grad():
        for start in range(0, len(images), batch_size):
            pred = model(images[start : start + batch_size])
            total += float(((pred - actions[start : start + batch_size]) ** 2).sum())
    return total / (len(images) * actions.shape[1])


def train_policy(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    images: np.ndarray,
    actions: np.ndarray,
    steps: int,
    batch_size: int,
    generator: torch.Generator,
    device: torch.device,
    progress: bool = True,
) -> dict[str, float]:
    """Take `steps` Adam steps on random minibatches of D's training split.

    Args:
        model: the policy, trained in place.
        optimizer: its optimizer (kept across iterations for a warm start).
        images: uint8 (N, C, H, W), all of D.
        actions: float32 (N, action_dim), the expert's labels.
        steps: number of gradient steps.
        batch_size: minibatch size.
        generator: source of the minibatch indices (seeded, for reproducible runs).
        device: where to train.
        progress: show a progress bar.

    Returns:
        {"train_loss", "val_loss", "train_samples", "val_samples", "train_seconds"}.
    """
    start = time.perf_counter()
    held_out = validation_mask(len(images))
    x = torch.from_numpy(images).to(device)
    y = torch.from_numpy(actions).to(device)
    train_idx = torch.from_numpy(np.flatnonzero(~held_out)).to(device)
    val_idx = torch.from_numpy(np.flatnonzero(held_out)).to(device)
    if len(train_idx) == 0:
        raise ValueError("the dataset has no training samples")
    model.train()
    running = []
    for _ in tqdm(range(steps), desc="train", leave=False, disable=not progress):
        pick = torch.randint(len(train_idx), (min(batch_size, len(train_idx)),), generator=generator)
        batch = train_idx[pick.to(device)]
        loss = nn.functional.mse_loss(model(x[batch]), y[batch])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        running.append(loss.item())
    # Report the loss of the last quarter of steps: the start of a warm-started run is stale.
    tail = running[-max(1, len(running) // 4) :] if running else [float("nan")]
    return {
        "train_loss": float(np.mean(tail)),
        "val_loss": mse(model, x[val_idx], y[val_idx]),
        "train_samples": int(len(train_idx)),
        "val_samples": int(len(val_idx)),
        "train_seconds": time.perf_counter() - start,
    }
