"""The paper's network (Young et al., CoRL 2020), trained from scratch.

224×224 RGB → the first five AlexNet convolutions (64-11/4, pool, 192-5, pool, 384-3, 256-3, 256-3,
pool: torchvision's ``AlexNet.features``, written out here since torchvision is not available and
no pretrained weights can be fetched) → one more 256-filter 3×3 convolution → :class:`ActionHeads`
(FC 512 → 256 → translation; latent + translation → 256 → rotation; a gripper classifier).

Example::

    >>> import torch
    >>> net = PaperNet(input_size=64)
    >>> tuple(net(torch.zeros(1, 3, 64, 64))["translation"].shape)
    (1, 3)
"""

from __future__ import annotations

import torch
from torch import nn

from policy.models.heads import ActionHeads


def alexnet_features(channels: int = 3) -> nn.Sequential:
    """torchvision's ``alexnet().features`` layer for layer (same shapes, so its weights would load;
    ``channels`` > 3: stacked frames of a policy with history)."""
    return nn.Sequential(
        nn.Conv2d(channels, 64, kernel_size=11, stride=4, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 192, kernel_size=5, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(192, 384, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(256, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
    )


class PaperNet(nn.Module):
    """``input_size`` is the crop side (224); the first FC layer's width follows from it. ``history``:
    the steps whose frames come stacked in (policy.preprocess; the paper's net sees one)."""

    def __init__(self, input_size: int = 224, chunk: int = 1, history: int = 1, mixture: int = 1) -> None:
        super().__init__()
        self.features = alexnet_features(3 * history)
        self.conv = nn.Sequential(nn.Conv2d(256, 256, kernel_size=3, padding=1), nn.ReLU(inplace=True))
        with torch.no_grad():
            n = self.conv(self.features(torch.zeros(1, 3 * history, input_size, input_size))).numel()
        self.heads = ActionHeads(n, chunk=chunk, mixture=mixture)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.heads(torch.flatten(self.conv(self.features(x)), 1))
