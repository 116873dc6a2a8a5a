"""Image conversion used identically by every task, in training, replay and demos."""

from __future__ import annotations

import os
import sys

import numpy as np

# ITU-R BT.601 luma weights for R, G, B.
GRAY_WEIGHTS = np.array([0.2989, 0.5870, 0.1140], dtype=np.float32)


def to_grayscale(rgb: np.ndarray) -> np.ndarray:
    """Convert an RGB image (H, W, 3) to a uint8 observation (1, H, W)."""
    gray = rgb[..., :3].astype(np.float32) @ GRAY_WEIGHTS
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)[None]


MIN_IMAGE_SIZE = 16  # the CNNs' three strided convolutions need at least this many pixels across


def check_env_args(
    render_modes: list[str], render_mode: str | None, image_size: int, display_vars: tuple[str, ...]
) -> None:
    """The checks every task's env constructor opens with.

    Args:
        render_modes: the env's metadata["render_modes"].
        render_mode: the one asked for.
        image_size: side of the observation image.
        display_vars: environment variables of which one must be set for render_mode="human".

    Raises:
        ValueError: an unknown render mode or an image smaller than MIN_IMAGE_SIZE.
        RuntimeError: render_mode="human" on Linux without a display.
    """
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes}, got {render_mode!r}")
    if image_size < MIN_IMAGE_SIZE:
        raise ValueError(f"image_size must be at least {MIN_IMAGE_SIZE}, got {image_size}")
    if render_mode == "human" and sys.platform.startswith("linux") and not any(map(os.environ.get, display_vars)):
        raise RuntimeError(
            f"render_mode='human' opens a window, which needs a display; {' and '.join(display_vars)} "
            f"{'is' if len(display_vars) == 1 else 'are'} not set"
        )
