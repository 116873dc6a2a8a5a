"""The CNN policy: a grayscale image in, an action out."""

from __future__ import annotations

import torch
from torch import nn


class ImagePolicy(nn.Module):
    """Convolutional policy mapping uint8 images (B, C, H, W) to actions (B, action_dim).

    Two constant channels holding each pixel's x and y coordinate are appended to the image
    (CoordConv), which makes "where is the robot" easy to read off for the dense layers.

    Args:
        in_channels: image channels (1 for grayscale, k for a stack of k frames).
        image_size: side of the square input image.
        action_dim: width of the action.
        action_scale: the head's outputs are multiplied by it, so that it predicts O(1) values.
        channels: output channels of the convolution layers.
        hidden: width of the fully connected layer.
        batch_norm: normalise each convolution's output over the batch. At the report's lr of
            1e-4 the plain network fitted franka_pick's labels too slowly to place the fingers
            within the grasp tolerance; with batch norm it fits them within a few iterations.
    """

    def __init__(
        self,
        in_channels: int,
        image_size: int,
        action_dim: int,
        action_scale: float = 1.0,
        channels: tuple[int, ...] = (16, 32, 32),
        hidden: int = 128,
        batch_norm: bool = False,
    ) -> None:
        super().__init__()
        self.action_scale = float(action_scale)
        ramp = torch.linspace(-1.0, 1.0, image_size)
        grid = torch.stack([ramp.view(1, -1).expand(image_size, -1), ramp.view(-1, 1).expand(-1, image_size)])
        self.register_buffer("coords", grid.unsqueeze(0), persistent=False)
        layers: list[nn.Module] = []
        prev = in_channels + 2
        for i, ch in enumerate(channels):
            kernel = 5 if i == 0 else 3
            layers.append(nn.Conv2d(prev, ch, kernel, stride=2, padding=kernel // 2, bias=not batch_norm))
            layers += [nn.BatchNorm2d(ch), nn.ReLU()] if batch_norm else [nn.ReLU()]
            prev = ch
        self.features = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            self.features.eval()  # a probe in train mode would move the batch norm statistics
            flat = self.features(torch.zeros(1, in_channels + 2, image_size, image_size)).shape[1]
            self.features.train()
        self.head = nn.Sequential(nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, action_dim))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.float() / 255.0
        x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], dim=1)
        return self.action_scale * self.head(self.features(x))
