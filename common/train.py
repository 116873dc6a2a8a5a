"""Supervised training of the policy on D: MSE to the expert's actions, Adam."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from common.cli import progress_bar
from common.dataset import AggregatedDataset
from common.settings import PRECISIONS

VALIDATION_EVERY = 10  # sample k of D is held out for validation when k % 10 == 0


def cosine_lr(peak: float, steps: int, warmup: float) -> Callable[[int], float]:
    """The learning rate at step 1..`steps` of an iteration: a linear warm-up over `warmup` of the steps
    to `peak`, then a cosine decay towards 0 (Loshchilov & Hutter 2017, restarted every iteration).

    Each iteration trains on a D grown by new states, so it starts again from the peak; the warm-up
    keeps that jump from undoing the last iteration's fit while Adam's moments catch up.
    """
    warm = max(1, round(warmup * steps)) if warmup > 0 else 0

    def lr_at(step: int) -> float:
        if step <= warm:
            return peak * step / warm
        return peak * 0.5 * (1 + math.cos(math.pi * (step - warm - 1) / max(1, steps - warm)))

    return lr_at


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


def trainable(
    policy: nn.Module, device: torch.device, lr: float, precision: str, channels_last: bool = False
) -> torch.optim.Adam:
    """Make `policy` ready to train in `precision`, in place, and return its Adam optimizer.

    It moves to `device`, and with `channels_last` or for bf16 to the channels-last memory layout;
    bf16 gets a fused Adam (see PRECISIONS).
    """
    _check_precision(precision)
    policy.to(device)
    if channels_last or precision == "bf16":
        policy.to(memory_format=torch.channels_last)
    return torch.optim.Adam(policy.parameters(), lr=lr, **({"fused": True} if precision == "bf16" else {}))


def _check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def minibatch_groups(
    train_idx: np.ndarray, takeovers: np.ndarray, batch_size: int, takeover_share: float
) -> list[tuple[np.ndarray, int]]:
    """Where each minibatch draws its samples: groups of indices of D, and how many from each.

    Uniformly from the training split; or, with a `takeover_share` > 0 (IWR's weighting, Mandlekar
    et al. 2020, at 0.5), that share from the expert's takeovers among them and the rest from the
    others, while both groups hold samples.
    """
    size = min(batch_size, len(train_idx))
    chosen = takeovers[train_idx]
    if takeover_share == 0 or chosen.all() or not chosen.any():
        return [(train_idx, size)]
    k = min(max(1, round(takeover_share * size)), size - 1)
    return [(train_idx[chosen], k), (train_idx[~chosen], size - k)]


def _split(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The indices of D's first n samples that train, and of those held out (validation_mask)."""
    held_out = validation_mask(n)
    if held_out.all():
        raise ValueError("the dataset has no training samples")
    return np.flatnonzero(~held_out), np.flatnonzero(held_out)


def adam_step(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    device: torch.device,
    bf16: bool,
    channels_last: bool = False,
    failed: torch.Tensor | None = None,
) -> float:
    """One Adam step on the minibatch (x, y), in bfloat16 autocast with `bf16`, the images channels-last with
    `channels_last` or `bf16`; its loss. With `failed` (1, 0, -1 unknown), the risk head's binary cross-entropy
    on the samples whose episode's outcome is known is added to it."""
    x = x.to(device, memory_format=torch.channels_last) if bf16 or channels_last else x.to(device)
    heads, risk = getattr(model, "heads", 1), None  # each head fits the labels on its own (common/model.py)
    with torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext():
        if failed is not None:
            pred, risk = model.forward_all(x)
        else:
            pred = model.forward_heads(x) if heads > 1 else model(x)
    target = y.to(device)
    loss = nn.functional.mse_loss(pred.float(), target.expand_as(pred) if pred.dim() == 3 else target)
    if risk is not None and (known := failed >= 0).any():
        outcome = failed[known].to(device, torch.float32)
        loss = loss + nn.functional.binary_cross_entropy_with_logits(risk.float()[known.to(device)], outcome)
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


def _set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    for group in optimizer.param_groups:
        group["lr"] = lr


def _minibatch(
    dataset: AggregatedDataset,
    groups: list[tuple[np.ndarray, int]],
    shift: int,
    generator: torch.Generator,
    failed: np.ndarray | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """A random minibatch of D: from each group of sample indices, its count of samples; the images shifted by up
    to `shift` pixels, the labels, and where `failed` gives D's outcomes (dataset.failed), the samples'."""
    picks = [indices[torch.randint(len(indices), (k,), generator=generator).numpy()] for indices, k in groups]
    picked = np.concatenate(picks) if len(picks) > 1 else picks[0]
    images, actions = dataset.gather(picked)
    x = torch.from_numpy(images)
    outcomes = torch.from_numpy(failed[picked]) if failed is not None else None
    return (random_shift(x, shift, generator) if shift > 0 else x), torch.from_numpy(actions), outcomes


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
    lr_at: Callable[[int], float] | None = None,
    channels_last: bool = False,
    takeover_share: float = 0.0,
) -> dict[str, float]:
    """Take `steps` Adam steps on random minibatches of D's training split.

    Args:
        model, optimizer: the policy, trained in place, and its optimizer (kept across iterations: a warm start).
        dataset: D: uint8 images and the expert's float32 labels.
        steps, batch_size: how many gradient steps, on minibatches of how many samples.
        generator, device: the source of the minibatch indices (seeded, for reproducible runs); where to train.
        progress: show a progress bar (on a terminal only).
        shift: if > 0, each training image is translated by up to this many pixels (random_shift).
        lr_at: the learning rate of each step (1 to `steps`), e.g. cosine_lr; None: the optimizer's own.
        precision, channels_last: "fp32" or "bf16" (PRECISIONS), and channels-last, as `trainable` made it.
        takeover_share: the share of each minibatch drawn from the expert's takeovers (minibatch_groups).

    Returns:
        {"train_loss": mean loss of the last quarter of steps, "val_loss": MSE on D's held-out split,
        "steps": the steps taken}.
    """
    train_idx, val_idx = _split(len(dataset))
    groups = minibatch_groups(train_idx, dataset.takeovers(), batch_size, takeover_share)
    _check_precision(precision)
    bf16, running, peak = precision == "bf16", [], optimizer.param_groups[0]["lr"]
    failed = dataset.failed() if getattr(model, "risk_head", None) is not None else None
    model.train()
    for step in progress_bar(range(1, steps + 1), desc="train", leave=False, enabled=progress):
        if lr_at is not None:
            _set_lr(optimizer, lr_at(step))
        x, y, outcomes = _minibatch(dataset, groups, shift, generator, failed)
        running.append(adam_step(model, optimizer, x, y, device, bf16, channels_last, outcomes))
        if not math.isfinite(running[-1]):
            raise FloatingPointError(f"the training loss became {running[-1]} at step {len(running)}; stopped")
    _set_lr(optimizer, peak)  # what the optimizer saves and a resumed run starts from
    # Report the loss of the last quarter of steps: the start of a warm-started run is stale.
    tail = running[-max(1, len(running) // 4) :] if running else [float("nan")]
    return {"train_loss": float(np.mean(tail)), "val_loss": mse(model, dataset, val_idx, device), "steps": len(running)}
