"""The one preprocessing function: a camera frame → the policy's input (DESIGN.md).

A frame of any size is squashed, without cropping, to 240×240 with ``cv2.INTER_AREA`` (exactly as
the pipeline makes its small frames, so the robot sees what training saw), then the centre 224×224
is cut out and normalised with the mean and std below. Training takes random 224 crops of the same
240 frames instead of the centre (``policy.augment``) and shares every other step. The parameters
are saved in each checkpoint's config and rebuilt from there by :func:`from_config`, so training,
offline evaluation and the robot use them unchanged. (The paper's code resized to 240 in training
and to 250 at test time.)

``history = h > 1``: the network sees the frames of the last ``h`` steps (t − h + 1 … t), each
preprocessed alone and stacked along the channels, oldest first — ``(B, 3h, crop, crop)``. A single
frame cannot show that the tool is slowing down, which is when a demonstrator closes the gripper.
An episode's first steps have no past: their earliest frame stands in for it (:meth:`Preprocess.stack`).

Example::

    >>> import numpy as np
    >>> pre = Preprocess()
    >>> x = pre(np.zeros((480, 640, 3), np.uint8))
    >>> tuple(x.shape), x.dtype
    ((1, 3, 224, 224), torch.float32)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import cached_property

import cv2
import numpy as np
import torch

from core.frames import SMALL
from core.training import MAX_HISTORY

NAME = "squash-area-centre-crop"
CROP = 224
# ImageNet's statistics: the encoders train from scratch, so any fixed pair would do; these keep
# inputs near zero mean and unit variance on ordinary indoor scenes.
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class Preprocess:
    """Frame → ``(B, 3, crop, crop)`` float tensor; ``size`` is the squashed frame's side, ``history``
    the steps whose frames the network sees together (:meth:`stack`)."""

    size: int = SMALL
    crop: int = CROP
    mean: tuple[float, ...] = field(default=MEAN)
    std: tuple[float, ...] = field(default=STD)
    name: str = NAME
    history: int = 1

    def __post_init__(self) -> None:
        if self.name != NAME:
            raise ValueError(f"unknown preprocessing {self.name!r}: this code knows {NAME!r}")
        if not 0 < self.crop <= self.size:
            raise ValueError(f"crop {self.crop} must lie in (0, size {self.size}]")
        if not 1 <= self.history <= MAX_HISTORY:
            raise ValueError(f"history {self.history} must be 1 (one frame) to {MAX_HISTORY} steps")

    @property
    def channels(self) -> int:
        """The network's input channels: RGB per step of history."""
        return 3 * self.history

    def stack(self, x: torch.Tensor) -> torch.Tensor:
        """One episode's consecutive preprocessed frames ``(N, 3, …)`` → each step with its history,
        ``(N, 3h, …)``: row t holds frames ``max(t − h + 1, 0) … t``, oldest first."""
        if self.history == 1:
            return x
        t = torch.arange(x.shape[0], device=x.device)
        return torch.cat([x[(t - k).clamp_(min=0)] for k in range(self.history - 1, -1, -1)], 1)

    def __call__(
        self, frames: np.ndarray | Sequence[np.ndarray], offsets: Sequence[tuple[int, int]] | None = None
    ) -> torch.Tensor:
        """RGB uint8 frame ``(H, W, 3)`` or a batch of them → normalised centre crops ``(B, 3, crop, crop)``;
        with ``offsets`` (``(y, x)`` of each crop's corner in the small frame, :func:`crop_offsets`)
        those crops of each frame instead, frame by frame: ``(B · len(offsets), 3, crop, crop)``.

        Equal, bit for bit, to ``normalise(centre_crop(small_tensor(frames)))``, but done on the uint8
        crop: one table look-up per pixel (the 256 values each channel can take, normalised by
        :meth:`normalise` itself) instead of three float passes over the whole small frame. The
        result is channels-last in memory, the layout the runtime feeds the network."""
        if isinstance(frames, np.ndarray) and frames.ndim == 3:
            frames = [frames]
        o = (self.size - self.crop) // 2
        c = self.crop
        crops = [
            np.ascontiguousarray(small[y : y + c, x : x + c])
            for small in map(self.small, frames)
            for y, x in offsets or [(o, o)]
        ]
        batch = np.stack([cv2.LUT(c, self._table) for c in crops])  # (B, crop, crop, 3) float32
        return torch.from_numpy(batch).permute(0, 3, 1, 2)

    @cached_property
    def _table(self) -> np.ndarray:
        """Each channel's 256 uint8 values, normalised: cv2.LUT's ``(256, 1, 3)`` float32 table."""
        values = torch.arange(256, dtype=torch.uint8).float().div_(255.0).view(1, 1, 256, 1).expand(1, 3, 256, 1)
        return np.ascontiguousarray(self.normalise(values)[0, :, :, 0].numpy().T).reshape(256, 1, 3)

    def small(self, frame: np.ndarray) -> np.ndarray:
        """The pipeline's small frame: the whole frame squashed to ``size × size`` (INTER_AREA)."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"expected an RGB uint8 frame (H, W, 3), got {frame.dtype} {frame.shape}")
        if frame.shape[:2] == (self.size, self.size):
            return frame
        return cv2.resize(frame, (self.size, self.size), interpolation=cv2.INTER_AREA)

    def small_tensor(self, frames: np.ndarray | Sequence[np.ndarray]) -> torch.Tensor:
        """Frames → small frames as a float tensor in [0, 1], ``(B, 3, size, size)``."""
        if isinstance(frames, np.ndarray) and frames.ndim == 3:
            frames = [frames]
        batch = np.stack([self.small(f) for f in frames])
        return torch.from_numpy(batch).permute(0, 3, 1, 2).float().div_(255.0)

    def centre_crop(self, x: torch.Tensor) -> torch.Tensor:
        """The centre ``crop × crop`` of ``(B, 3, size, size)`` (rounding the offset down, as training's centre)."""
        o = (self.size - self.crop) // 2
        return x[..., o : o + self.crop, o : o + self.crop]

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """[0, 1] images ``(B, 3k, …)`` (k stacked frames) → the network's input scale (on ``x``'s device)."""
        k = x.shape[1] // 3
        mean = torch.tensor(self.mean, device=x.device, dtype=x.dtype).repeat(k).view(1, 3 * k, 1, 1)
        std = torch.tensor(self.std, device=x.device, dtype=x.dtype).repeat(k).view(1, 3 * k, 1, 1)
        return (x - mean) / std

    def to_config(self) -> dict:
        d = asdict(self)
        d["mean"], d["std"] = list(self.mean), list(self.std)
        if self.history == 1:
            del d["history"]  # a one-frame policy's config as before history existed (same hash)
        return d


def crop_offsets(span: int, count: int) -> list[tuple[int, int]]:
    """``(y, x)`` corners of ``count`` (``core.action.TEST_CROPS``) crops with ``span`` = size − crop
    pixels of room: 1 the centre (training's own, rounded down), 5 the centre and the four corners,
    9 a 3×3 grid (corners, edges' middles and the centre) — the extremes of training's random crop."""
    from core.action import TEST_CROPS

    if count not in TEST_CROPS:
        raise ValueError(f"test crops must be one of {TEST_CROPS}, not {count}")
    o = span // 2
    if count == 1:
        return [(o, o)]
    if count == 5:
        return [(o, o), (0, 0), (0, span), (span, 0), (span, span)]
    return [(y, x) for y in (0, o, span) for x in (0, o, span)]


def from_config(config: dict | None) -> Preprocess:
    """The preprocessing a checkpoint saved (``config["preprocess"]``); the default when absent."""
    if not config:
        return Preprocess()
    c = dict(config)
    return Preprocess(
        size=int(c.get("size", SMALL)),
        crop=int(c.get("crop", CROP)),
        mean=tuple(c.get("mean", MEAN)),
        std=tuple(c.get("std", STD)),
        name=c.get("name", NAME),
        history=int(c.get("history", 1)),
    )
