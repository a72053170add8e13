"""A small fingertip heatmap network, trained from scratch (no weights can be downloaded here).

Input: an RGB frame resized to 160×160; output: one heatmap per fingertip at stride 4. The
position is the soft-argmax of the heatmap (sub-pixel, and differentiable, so it is trained on
coordinates too); the confidence is the heatmap's peak after a sigmoid.
"""

from __future__ import annotations

import torch
from torch import nn

INPUT = 160
STRIDE = 4


def _block(i: int, o: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, stride, 1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))


class FingerNet(nn.Module):
    def __init__(self, width: int = 1) -> None:
        super().__init__()
        c = [12 * width, 16 * width, 24 * width, 32 * width, 48 * width]
        self.stem = nn.Sequential(_block(3, c[0], 2), _block(c[0], c[1], 2), _block(c[1], c[2], 1))  # /4
        self.down = nn.Sequential(_block(c[2], c[3], 2), _block(c[3], c[3], 1), _block(c[3], c[4], 2),
                                  _block(c[4], c[4], 1))  # /16
        self.up = nn.Sequential(nn.Upsample(scale_factor=4, mode="bilinear", align_corners=False),
                                _block(c[4], c[2], 1))
        self.head = nn.Sequential(_block(2 * c[2], c[2], 1), nn.Conv2d(c[2], 2, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = self.stem(x)
        return self.head(torch.cat([s, self.up(self.down(s))], dim=1))  # logits (B, 2, H/4, W/4)


def soft_argmax(logits: torch.Tensor, beta: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Expected (x, y) in input pixels per heatmap, and the peak confidence in [0, 1]."""
    b, k, h, w = logits.shape
    p = torch.softmax(beta * logits.reshape(b, k, -1), dim=-1).reshape(b, k, h, w)
    ys = (torch.arange(h, dtype=logits.dtype, device=logits.device) + 0.5) * STRIDE - 0.5
    xs = (torch.arange(w, dtype=logits.dtype, device=logits.device) + 0.5) * STRIDE - 0.5
    x = (p.sum(dim=2) * xs).sum(dim=-1)
    y = (p.sum(dim=3) * ys).sum(dim=-1)
    conf = torch.sigmoid(logits.reshape(b, k, -1).max(dim=-1).values)
    return torch.stack([x, y], dim=-1), conf
