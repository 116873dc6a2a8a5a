"""The CNN policy: a grayscale image in, an action out."""

from __future__ import annotations

import torch
from torch import nn


class ImagePolicy(nn.Module):
    """Convolutional policy mapping uint8 images (B, C, H, W) to actions (B, action_dim).

    Two constant channels holding each pixel's x and y coordinate are appended to the image
    (CoordConv), which makes "where is the robot" easy to read off for the dense layers.

    Args:
        in_channels: image channels (1: the tasks' observations are grayscale).
        image_size: side of the square input image.
        action_dim: width of the action.
        action_scale: the head's outputs are multiplied by it, so that it predicts O(1) values.
        channels: output channels of the convolution layers.
        hidden: width of the fully connected layer.
        batch_norm: normalise each convolution's output over the batch. At the report's lr of
            1e-4 the plain network fitted franka_pick's labels too slowly to place the fingers
            within the grasp tolerance; with batch norm it fits them within a few iterations.
        heads: dense heads on the one convolutional trunk, each initialised on its own and trained
            on the same labels; the policy acts with their mean, and where they disagree the state
            is novel to it (`novelty`, the robot's gate in common/gates.py).
        risk: a dense head more on the trunk, whose logit says whether the episode fails from this
            state (`forward_all`), trained on the run's own outcomes (common/train.py).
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
        heads: int = 1,
        risk: bool = False,
    ) -> None:
        super().__init__()
        self.action_scale = float(action_scale)
        self.register_buffer("coords", _coordinate_grid(image_size, image_size).unsqueeze(0), persistent=False)
        layers: list[nn.Module] = []
        prev = in_channels + 2
        for i, ch in enumerate(channels):
            kernel = 5 if i == 0 else 3
            layers.append(nn.Conv2d(prev, ch, kernel, stride=2, padding=kernel // 2, bias=not batch_norm))
            # In place: the same values and gradients, one activation-sized copy less per layer.
            layers += [nn.BatchNorm2d(ch), nn.ReLU(inplace=True)] if batch_norm else [nn.ReLU(inplace=True)]
            prev = ch
        self.features = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            self.features.eval()  # a probe in train mode would move the batch norm statistics
            flat = self.features(torch.zeros(1, in_channels + 2, image_size, image_size)).shape[1]
            self.features.train()
        self.head = _dense_head(flat, hidden, action_dim)
        # After the first head, so that a policy of one head is initialised as before heads existed.
        self.extra_heads = nn.ModuleList(_dense_head(flat, hidden, action_dim) for _ in range(heads - 1))
        self.risk_head = _dense_head(flat, hidden, 1) if risk else None

    @property
    def heads(self) -> int:
        return 1 + len(self.extra_heads)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if not self.extra_heads:
            return self.action_scale * self.head(self._trunk(images))
        return self.forward_heads(images).mean(dim=0)

    def forward_heads(self, images: torch.Tensor) -> torch.Tensor:
        """Each head's action: (heads, B, action_dim)."""
        return self.forward_all(images)[0]

    def forward_all(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Each head's action (heads, B, action_dim), and the risk head's failure logit (B,), or None without it."""
        features = self._trunk(images)
        actions = self.action_scale * torch.stack([head(features) for head in (self.head, *self.extra_heads)])
        return actions, (self.risk_head(features)[:, 0] if self.risk_head is not None else None)

    def _trunk(self, images: torch.Tensor) -> torch.Tensor:
        x = images.float() / 255.0
        x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], dim=1)
        return self.features(x)


def _dense_head(flat: int, hidden: int, action_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(flat, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, action_dim))


def novelty(heads_actions: torch.Tensor, scale: float) -> torch.Tensor:
    """How far a policy's heads disagree at each state: the variance of their actions (heads, B, A) across
    heads, in units of `scale` squared, averaged over the action's components (ThriftyDAgger's novelty). (B,)"""
    return (heads_actions / scale).var(dim=0).mean(dim=-1)


class FieldPolicy(nn.Module):
    """Policy that computes an action for every place in the image and reads it off where the robot is.

    A convolutional trunk keeps a 1/4-resolution feature map. Two spatial softmaxes (Levine et
    al. 2016) find two things: a target (its expected position g) and the agent (weights a over
    the map's cells). At every cell p a small per-cell network turns the trunk's features there
    and the offset g - p into an action; the output is those actions averaged under a. Apart from
    the two softmaxes every operation is local (the trunk sees 33 pixels across) and, unlike
    ImagePolicy, the trunk gets no pixel coordinates, so a world's picture is hard to memorise
    and what the policy learns about a face near the robot, or about heading for the goal, holds
    in other layouts. Images may have any size; the map is ceil(side / 4) cells on each side.

    Args:
        in_channels: image channels.
        action_dim: width of the action.
        action_scale: the outputs are multiplied by it.
        channels: width of the trunk.
        hidden: width of the per-cell network.
    """

    def __init__(
        self,
        in_channels: int,
        action_dim: int,
        action_scale: float = 1.0,
        channels: int = 32,
        hidden: int = 128,
    ) -> None:
        super().__init__()
        self.action_scale = float(action_scale)
        blocks = [
            (in_channels, channels // 2, 5, 2, 1),
            (channels // 2, channels, 3, 2, 1),
            (channels, channels, 3, 1, 1),
            (channels, channels, 3, 1, 2),
        ]  # (in, out, kernel, stride, dilation)
        layers: list[nn.Module] = []
        for c_in, c_out, kernel, stride, dilation in blocks:
            pad = dilation * (kernel // 2)
            layers += [
                nn.Conv2d(c_in, c_out, kernel, stride, pad, dilation, bias=False),
                nn.BatchNorm2d(c_out),
                nn.ReLU(inplace=True),
            ]
        self.trunk = nn.Sequential(*layers)
        self.locate = nn.Conv2d(channels, 2, 1)  # logits of the target's and the agent's softmax
        self.field = nn.Sequential(
            nn.Conv2d(channels + 2, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, action_dim, 1)
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 images (B, C, H, W) to actions (B, action_dim)."""
        features = self.trunk(images.float() / 255.0)
        cells = _coordinate_grid(*features.shape[2:], device=features.device)  # (2, rows, cols)
        weights = torch.softmax(self.locate(features).flatten(2), dim=2)  # (B, 2, rows*cols)
        target = weights[:, 0] @ cells.flatten(1).T  # (B, 2)
        offset = target[:, :, None, None] - cells
        actions = self.field(torch.cat([features, offset], dim=1)).flatten(2)  # (B, A, rows*cols)
        return self.action_scale * (actions * weights[:, 1:2]).sum(2)


def _coordinate_grid(rows: int, cols: int, device: torch.device | None = None) -> torch.Tensor:
    """(2, rows, cols): each pixel's x and y, each from -1 to 1."""
    xs = torch.linspace(-1.0, 1.0, cols, device=device)
    ys = torch.linspace(-1.0, 1.0, rows, device=device)
    return torch.stack([xs.view(1, -1).expand(rows, -1), ys.view(-1, 1).expand(-1, cols)])
