"""The franka_pick policy: a 64x64 grayscale camera image in, (dx, dy, dz, gripper) out."""

from __future__ import annotations

from common.model import ImagePolicy


def build_policy(image_size: int = 64) -> ImagePolicy:
    """CNN for franka_pick; its actions are panda-gym's end-effector commands in [-1, 1].

    Args:
        image_size: side of the observation image.
    """
    return ImagePolicy(in_channels=1, image_size=image_size, action_dim=4, action_scale=1.0, batch_norm=True)
