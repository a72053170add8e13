"""ResNet-18 with GroupNorm and a spatial softmax, trained from scratch (as robomimic and Diffusion
Policy do for small data): batch statistics are unreliable at batch 16 of correlated frames, so
GroupNorm replaces BatchNorm, and the spatial softmax turns the last feature map into keypoint
coordinates, which keep where things are (average pooling throws that away).

Example::

    >>> import torch
    >>> net = ResNetPolicy(input_size=64, width=16)
    >>> tuple(net(torch.zeros(2, 3, 64, 64))["rotation"].shape)
    (2, 6)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from policy.models.heads import ActionHeads


def group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)  # 16 channels a group (Diffusion Policy)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = group_norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = group_norm(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), group_norm(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)), inplace=True)
        y = self.norm2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)), inplace=True)


class SpatialSoftmax(nn.Module):
    """Feature map → ``keypoints`` expected (x, y) positions in [−1, 1] (robomimic's, with a learnt temperature)."""

    def __init__(self, channels: int, keypoints: int = 32) -> None:
        super().__init__()
        self.project = nn.Conv2d(channels, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        logits = self.project(x).flatten(2) / self.log_temperature.exp()
        p = torch.softmax(logits, dim=-1)
        ys, xs = torch.meshgrid(
            torch.linspace(-1, 1, h, device=x.device), torch.linspace(-1, 1, w, device=x.device), indexing="ij"
        )
        ex = (p * xs.reshape(1, 1, -1)).sum(-1)
        ey = (p * ys.reshape(1, 1, -1)).sum(-1)
        return torch.cat([ex, ey], 1)


class ResNetPolicy(nn.Module):
    """``width`` is the first stage's channels (64 in ResNet-18); stages double it; ``history``: the
    steps whose frames come stacked in (policy.preprocess)."""

    def __init__(
        self,
        input_size: int = 224,
        width: int = 64,
        keypoints: int = 32,
        chunk: int = 1,
        history: int = 1,
        mixture: int = 1,
    ) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3 * history, width, 7, 2, 3, bias=False),
            group_norm(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        blocks, cin = [], width
        for i in range(4):
            cout = width * 2**i
            blocks += [BasicBlock(cin, cout, 1 if i == 0 else 2), BasicBlock(cout, cout, 1)]
            cin = cout
        self.blocks = nn.Sequential(*blocks)
        self.pool = SpatialSoftmax(cin, keypoints)
        self.heads = ActionHeads(2 * keypoints, chunk=chunk, mixture=mixture)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.heads(self.pool(self.blocks(self.stem(x))))
