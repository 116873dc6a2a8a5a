"""Supervised training of the policy on D: MSE to the expert's actions, Adam."""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from common.dataset import AggregatedDataset

VALIDATION_EVERY = 10  # sample k of D is held out for validation when k % 10 == 0


def validation_mask(n: int) -> np.ndarray:
    """Which of D's first n samples are held out. Fixed by index, so a sample never changes side as D grows."""
    return np.arange(n) % VALIDATION_EVERY == 0


def mse(model: nn.Module, dataset: AggregatedDataset, indices: np.ndarray, device: torch.device,
        batch_size: int = 128) -> float:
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


def train_policy(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    dataset: AggregatedDataset,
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
        dataset: D: uint8 images and the expert's float32 labels.
        steps: number of gradient steps.
        batch_size: minibatch size.
        generator: source of the minibatch indices (seeded, for reproducible runs).
        device: where to train.
        progress: show a progress bar.

    Returns:
        {"train_loss", "val_loss", "train_samples", "val_samples", "train_seconds"}.
    """
    start = time.perf_counter()
    held_out = validation_mask(len(dataset))
    train_idx, val_idx = np.flatnonzero(~held_out), np.flatnonzero(held_out)
    if len(train_idx) == 0:
        raise ValueError("the dataset has no training samples")
    model.train()
    running = []
    for _ in tqdm(range(steps), desc="train", leave=False, disable=not progress):
        pick = torch.randint(len(train_idx), (min(batch_size, len(train_idx)),), generator=generator)
        images, actions = dataset.gather(train_idx[pick.numpy()])
        loss = nn.functional.mse_loss(model(torch.from_numpy(images).to(device)), torch.from_numpy(actions).to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        running.append(loss.item())
    # Report the loss of the last quarter of steps: the start of a warm-started run is stale.
    tail = running[-max(1, len(running) // 4) :] if running else [float("nan")]
    return {
        "train_loss": float(np.mean(tail)),
        "val_loss": mse(model, dataset, val_idx, device),
        "train_samples": int(len(train_idx)),
        "val_samples": int(len(val_idx)),
        "train_seconds": time.perf_counter() - start,
    }
