"""Figures: learning curves and per-episode error curves, written atomically as PNG."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from common.fileio import atomic_write_bytes


def subplots(ncols: int = 1, figsize: tuple[float, float] = (6, 4)) -> tuple[Figure, list[Axes]]:
    """A figure with `ncols` axes side by side.

    It is built without pyplot, so drawing neither picks a matplotlib backend for the process
    nor keeps the figure in pyplot's registry.
    """
    fig = Figure(figsize=figsize)
    return fig, list(fig.subplots(1, ncols, squeeze=False)[0])


def save_png(fig: Figure, path: str | Path) -> None:
    """Write the figure as a PNG, atomically."""
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(path, buffer.getvalue())


def plot_learning_curve(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Validation success and losses against iteration, saved as a PNG."""
    it = [r["iteration"] for r in rows]
    fig, (ax1, ax2) = subplots(2, figsize=(10, 3.8))
    scored = [r for r in rows if r["val_success_rate"] is not None]  # --val-every passes over the others
    ax1.plot([r["iteration"] for r in scored], [r["val_success_rate"] for r in scored], marker="o")
    ax1.set(xlabel="iteration", ylabel="validation success rate", ylim=(-0.05, 1.05), title=title)
    ax1.grid(True)
    ax2.plot(it, [r["train_loss"] for r in rows], label="train")
    ax2.plot(it, [r["val_loss"] for r in rows], label="validation")
    ax2.set(xlabel="iteration", ylabel="MSE to expert action", yscale="log", title="loss")
    ax2.grid(True)
    ax2.legend()
    save_png(fig, path)


def plot_error_curves(episodes, path: str | Path, title: str, threshold: float | None = None) -> None:
    """Each recorded error series of each episode against timestep (the report's Figures 4 and 8).

    Args:
        episodes: rollout.Episode objects recorded with record=True.
        path: PNG to write.
        title: figure title.
        threshold: success distance, drawn as a dashed line.
    """
    names = list(episodes[0].series[0]) if episodes and episodes[0].series else []
    fig, axes = subplots(max(1, len(names)), figsize=(6 * max(1, len(names)), 4))
    for ax, name in zip(axes, names, strict=False):
        for ep in episodes:
            ax.plot([s[name] for s in ep.series], color="tab:blue" if ep.success else "tab:red", alpha=0.8, lw=1.2)
        if threshold is not None:
            ax.axhline(threshold, color="k", ls="--", lw=1)
        ax.set(xlabel="timestep", ylabel=name, title=title)
        ax.grid(True)
    save_png(fig, path)
