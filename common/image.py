"""Image conversion used identically by every task, in training, replay and demos."""

from __future__ import annotations

import numpy as np

# ITU-R BT.601 luma weights for R, G, B.
GRAY_WEIGHTS = np.array([0.2989, 0.5870, 0.1140], dtype=np.float32)


def to_grayscale(rgb: np.ndarray) -> np.ndarray:
    """Convert an RGB image (H, W, 3) to a uint8 observation (1, H, W)."""
    gray = rgb[..., :3].astype(np.float32) @ GRAY_WEIGHTS
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)[None]


MIN_IMAGE_SIZE = 16  # the CNNs' three strided convolutions need at least this many pixels across
# ImagePolicy's first dense layer grows with the square of the side: at 256 it holds 67M weights.
MAX_IMAGE_SIZE = 256
