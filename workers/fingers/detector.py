"""The fingertip detector: its network, its input, and inference (load, save, predict).

A small heatmap network trained from scratch (no weights can be downloaded here). Input: an RGB
frame warped to 160×160 (scaled about its centre, aspect kept); output: one heatmap per fingertip
at stride 4. The position is the soft-argmax of the heatmap (sub-pixel, and differentiable, so it
is trained on coordinates too); the confidence is the heatmap's peak after a sigmoid.

The gripper threshold (``ckpt["gripper"]``) is calibrated and applied on the fingertip distance in
the pixels of the **small frames** (``core.frames.SMALL``, the 240×240 squashed copies), whatever
size the images have that the detector is trained on or run over: a detector trained on
full-resolution labels and run on small frames compares like with like.

Training (``workers.fingers.train``) imports this module, never the other way round.

Example::

    ckpt = load("finger.pt")
    pred = predict_array(ckpt, frames)            # (N, H, W, 3) RGB uint8
    pred["tips"].shape, pred["distance"].shape    # (N, 2, 2) image pixels, (N,) small-frame pixels
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from core.frames import SMALL

INPUT = 160
STRIDE = 4


def _block(i: int, o: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, stride, 1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))


class FingerNet(nn.Module):
    def __init__(self, width: int = 1) -> None:
        super().__init__()
        c = [12 * width, 16 * width, 24 * width, 32 * width, 48 * width]
        self.stem = nn.Sequential(_block(3, c[0], 2), _block(c[0], c[1], 2), _block(c[1], c[2], 1))  # /4
        self.down = nn.Sequential(
            _block(c[2], c[3], 2), _block(c[3], c[3], 1), _block(c[3], c[4], 2), _block(c[4], c[4], 1)
        )  # /16
        self.up = nn.Sequential(
            nn.Upsample(scale_factor=4, mode="bilinear", align_corners=False), _block(c[4], c[2], 1)
        )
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


def input_warp(w: int, h: int, angle: float = 0.0, scale: float = 1.0, tx: float = 0.0, ty: float = 0.0) -> np.ndarray:
    """The 2×3 affine map from a ``w×h`` image to the network's input (training adds a random
    rotation, scale and shift; inference uses none)."""
    s = INPUT / max(h, w)
    c, sn = math.cos(angle) * scale * s, math.sin(angle) * scale * s
    cx, cy = (w - 1) / 2, (h - 1) / 2
    return np.array(
        [[c, -sn, (INPUT - 1) / 2 - c * cx + sn * cy + tx], [sn, c, (INPUT - 1) / 2 - sn * cx - c * cy + ty]],
        dtype=np.float32,
    )


def to_input(img: np.ndarray) -> np.ndarray:
    """An RGB image as the network sees it at inference: ``(INPUT, INPUT, 3)`` floats in [0, 1]."""
    h, w = img.shape[:2]
    out = cv2.warpAffine(img, input_warp(w, h), (INPUT, INPUT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out.astype(np.float32) / 255.0


def _net(ckpt: dict) -> FingerNet:
    net = FingerNet()
    net.load_state_dict(ckpt["state_dict"])
    net.eval()
    return net


def small_frame_distance(tips: np.ndarray, w: int, h: int) -> np.ndarray:
    """Distance between the two fingertips ``(N, 2, 2)`` of ``w×h`` images, in small-frame pixels."""
    scale = np.array([SMALL / w, SMALL / h])
    return np.linalg.norm((tips[:, 0] - tips[:, 1]) * scale, axis=1)


def predict_array(ckpt: dict, imgs: np.ndarray, batch: int = 64) -> dict:
    """For ``(N, H, W, 3)`` RGB images: fingertips in the images' own pixels ``tips (N, 2, 2)``,
    their confidences ``(N, 2)``, and the distance between them in small-frame pixels ``(N,)``."""
    net = _net(ckpt)
    h, w = imgs.shape[1:3]
    tips, confs = [], []
    with torch.no_grad():
        for i in range(0, len(imgs), batch):
            x = torch.from_numpy(np.stack([to_input(im) for im in imgs[i : i + batch]]).transpose(0, 3, 1, 2))
            xy, conf = soft_argmax(net(x.float()))
            tips.append(xy.numpy())
            confs.append(conf.numpy())
    xy = np.concatenate(tips)
    s = max(h, w) / INPUT  # back to image pixels (the warp centred and scaled about the middle)
    xy = (xy - (INPUT - 1) / 2) * s + np.array([(w - 1) / 2, (h - 1) / 2])
    return {"tips": xy, "confidence": np.concatenate(confs), "distance": small_frame_distance(xy, w, h)}


def save(ckpt: dict, path: Path) -> None:
    torch.save(ckpt, path)


def load(path: Path) -> dict:
    """A checkpoint from :func:`save`; tensors and plain values only (no pickled code is run)."""
    return torch.load(path, map_location="cpu", weights_only=True)
