"""Figures: learning curves and per-episode error curves, written atomically as PNG."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from common.fileio import atomic_write_bytes


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> None:
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png", dpi=100)
    _pyplot().close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def plot_learning_curve(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Validation success and losses against iteration, saved as a PNG."""
    plt = _pyplot()
    it = [r["iteration"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(it, [r["val_success_rate"] for r in rows], marker="o")
    ax1.set(xlabel="iteration", ylabel="validation success rate", ylim=(-0.05, 1.05), title=title)
    ax1.grid(True)
    ax2.plot(it, [r["train_loss"] for r in rows], label="train")
    ax2.plot(it, [r["val_loss"] for r in rows], label="validation")
    ax2.set(xlabel="iteration", ylabel="MSE to expert action", yscale="log", title="loss")
    ax2.grid(True)
    ax2.legend()
    _save(fig, path)


def plot_error_curves(episodes, path: str | Path, title: str, threshold: float | None = None) -> None:
    """Each recorded error series of each episode against timestep (the report's Figures 4 and 8).

    Args:
        episodes: rollout.Episode objects recorded with record=True.
        path: PNG to write.
        title: figure title.
        threshold: success distance, drawn as a dashed line.
    """
    plt = _pyplot()
    names = list(episodes[0].series[0]) if episodes and episodes[0].series else []
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(6 * max(1, len(names)), 4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=False):
        for ep in episodes:
            ax.plot([s[name] for s in ep.series], color="tab:blue" if ep.success else "tab:red", alpha=0.8, lw=1.2)
        if threshold is not None:
            ax.axhline(threshold, color="k", ls="--", lw=1)
        ax.set(xlabel="timestep", ylabel=name, title=title)
        ax.grid(True)
    _save(fig, path)
