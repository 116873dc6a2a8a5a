"""The franka_pick policy: a 64x64 grayscale camera image (the stack's: three) in, (dx, dy, dz, gripper) out."""

from __future__ import annotations

from common.model import ImagePolicy


def build_policy(image_size: int = 64, in_channels: int = 1, heads: int = 1, risk: bool = False) -> ImagePolicy:
    """CNN for franka_pick; its actions are panda-gym's end-effector commands in [-1, 1].

    Args:
        image_size: side of the observation image.
        in_channels: images per observation: 1, or the stack variant's 3 views.
        heads, risk: dense heads on the trunk (ImagePolicy; 2 or more let the robot ask for help), and
            whether it has a risk head.
    """
    return ImagePolicy(in_channels, image_size, 4, 1.0, batch_norm=True, heads=heads, risk=risk)
