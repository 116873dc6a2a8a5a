"""Figures of bench/run.py, written atomically as PNG."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from common.plots import save_png, subplots


def _with_interval(ax, x: list[float], rows: list[dict[str, Any]], label: str) -> None:
    """Success rate against x, with its Wilson 95% interval as a band."""
    low, high = zip(*(r["wilson95"] for r in rows), strict=True)
    (line,) = ax.plot(x, [r["success_rate"] for r in rows], marker="o", label=label)
    ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2)


def plot_label_curve(curves: dict[str, list[dict[str, Any]]], path: Path, title: str) -> None:
    """Test success against the number of expert labels in D, one line per method.

    Args:
        curves: method -> rows with "expert_labels", "success_rate" and "wilson95".
        path: PNG to write.
        title: figure title.
    """
    fig, (ax,) = subplots()
    for name, rows in curves.items():
        _with_interval(ax, [r["expert_labels"] for r in rows], rows, name)
    ax.set(xlabel="expert labels (samples in D)", ylabel="test success rate", ylim=(-0.05, 1.05), title=title)
    ax.grid(True)
    ax.legend()
    save_png(fig, path)


def plot_beta_sweep(sweep: list[dict[str, Any]], path: Path, title: str) -> None:
    """Test success of best.pth against the beta base b, pooled over training seeds."""
    fig, (ax,) = subplots()
    rows = [{"success_rate": r["pooled_success_rate"], "wilson95": r["pooled_wilson95"]} for r in sweep]
    _with_interval(ax, [r["beta_base"] for r in sweep], rows, "best.pth")
    ax.set(xlabel="b (beta_i = b^(i-1))", ylabel="test success rate", ylim=(-0.05, 1.05), title=title)
    ax.grid(True)
    save_png(fig, path)


def plot_covariate_shift(curves: dict[str, list[dict[str, Any]]], path: Path, title: str) -> None:
    """Action MSE to the expert on the expert's states and on the policy's own, against iteration."""
    fig, (ax,) = subplots()
    for name, rows in curves.items():
        it = [r["iteration"] for r in rows]
        (line,) = ax.plot(it, [r["mse_own_states"] for r in rows], marker="o", label=f"{name}, own states")
        ax.plot(
            it,
            [r["mse_expert_states"] for r in rows],
            marker="s",
            ls="--",
            color=line.get_color(),
            label=f"{name}, expert's states",
        )
    ax.set(xlabel="iteration", ylabel="MSE to expert action", yscale="log", title=title)
    ax.grid(True)
    ax.legend()
    save_png(fig, path)


def plot_train_cost(runs: dict[str, list[dict[str, Any]]], path: Path, title: str) -> None:
    """Training seconds per iteration against dataset size, one line per way of training."""
    fig, (ax,) = subplots()
    for name, rows in runs.items():
        ax.plot([r["dataset_samples"] for r in rows], [r["train_seconds"] for r in rows], marker="o", label=name)
    ax.set(xlabel="samples in D", ylabel="training seconds per iteration", ylim=(0, None), title=title)
    ax.grid(True)
    ax.legend()
    save_png(fig, path)


def plot_visits(positions: dict[str, np.ndarray], draw_world: Callable[[Any], float], path: Path, title: str) -> None:
    """Heatmaps of the visited robot positions (n, 2) over the task's world, one panel per driver.

    Args:
        positions: driver -> its positions.
        draw_world: the task's Task.draw_world: draws the world on an Axes and returns its side.
        path: PNG to write.
        title: figure title.
    """
    fig, axes = subplots(len(positions), figsize=(4 * len(positions), 4))
    for ax, (name, xy) in zip(axes, positions.items(), strict=True):
        size = draw_world(ax)
        edges = np.linspace(0.0, size, 51)
        counts, _, _ = np.histogram2d(xy[:, 1], xy[:, 0], bins=(edges, edges))
        # Unvisited cells stay white; a log scale keeps the rarely visited ones visible.
        ax.imshow(np.ma.masked_equal(np.log1p(counts), 0), extent=(0, size, size, 0), cmap="viridis")
        ax.set(title=f"{title}: {name}", xlabel="x", ylabel="y", xlim=(0, size), ylim=(size, 0))
    save_png(fig, path)
