"""A small convolutional encoder with a spatial soft-argmax, for small data and small CPUs.

The deep spatial autoencoder's layout (Levine, Finn et al., "End-to-End Training of Deep
Visuomotor Policies", 2016): a few convolutions at a quarter of the input's resolution, then each
of ``keypoints`` learnt feature maps reduced to the expected (x, y) of its softmax — where the
object, the target and the fingers are — concatenated with the feature maps' global averages
(what is there: the fingers' opening, colours). At 88×88 input the keypoints are read on a 22×22
map (ResNet-18's stride-32 map would be 3×3). GroupNorm, as in :mod:`policy.models.resnet`.

Example::

    >>> import torch
    >>> net = SpatialPolicy(input_size=64, width=16)
    >>> tuple(net(torch.zeros(2, 3, 64, 64))["translation"].shape)
    (2, 3)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from policy.models.heads import ActionHeads
from policy.models.resnet import SpatialSoftmax, group_norm


def conv(cin: int, cout: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), group_norm(cout), nn.ReLU(inplace=True)
    )


class SpatialPolicy(nn.Module):
    """``width`` channels after the first convolution, twice and four times that deeper; ``history``:
    the steps whose frames come stacked in (policy.preprocess)."""

    def __init__(
        self,
        input_size: int = 88,
        width: int = 32,
        keypoints: int = 32,
        chunk: int = 1,
        history: int = 1,
        mixture: int = 1,
    ) -> None:
        super().__init__()  # input_size: any works (the keypoints are read on a quarter-size map)
        self.encoder = nn.Sequential(
            conv(3 * history, width, 5, 2),
            conv(width, 2 * width, 3, 1),
            conv(2 * width, 2 * width, 3, 2),
            conv(2 * width, 4 * width, 3, 1),
            conv(4 * width, 4 * width, 3, 1),
        )
        self.pool = SpatialSoftmax(4 * width, keypoints)
        self.heads = ActionHeads(2 * keypoints + 4 * width, chunk=chunk, mixture=mixture)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        f = self.encoder(x)
        return self.heads(torch.cat([self.pool(f), F.adaptive_avg_pool2d(f, 1).flatten(1)], 1))
