"""The path2d policy: a 64x64 grayscale image in, a 2D velocity out."""

from __future__ import annotations

from torch import nn

from common.model import FieldPolicy, ImagePolicy

POLICIES = ("image", "image-bn", "field")  # dagger_path2d's --policy: ImagePolicy, with batch norm, FieldPolicy


def build_policy(
    image_size: int = 64,
    max_speed: float = 4.0,
    batch_norm: bool = False,
    field: bool = False,
    heads: int = 1,
    risk: bool = False,
) -> nn.Module:
    """CNN for path2d.

    Args:
        image_size: side of the observation image.
        max_speed: the env's speed limit, used to scale the outputs to O(1).
        batch_norm: normalise each convolution's output over the batch (common.model.ImagePolicy).
        field: a common.model.FieldPolicy (it always normalises), which carries over to unseen
            random layouts; else an ImagePolicy.
        heads, risk: an ImagePolicy's dense heads on its trunk (2 or more let the robot ask for help), and
            whether it has a risk head.
    """
    if field:
        if heads > 1 or risk:
            raise ValueError("a field policy has one head")
        return FieldPolicy(in_channels=1, action_dim=2, action_scale=max_speed)
    return ImagePolicy(1, image_size, 2, max_speed, batch_norm=batch_norm, heads=heads, risk=risk)
