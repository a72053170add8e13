"""Training augmentations, batched torch ops on the batch's device, each drawn per sample.

Names (each a flag in the training config, in the paper's set):

- ``crop``: a random ``crop × crop`` window of the small frame (off: the centre, as at inference);
- ``jitter``: brightness, contrast and saturation each scaled by a factor in [0.8, 1.2];
- ``rotate``: the image turned by an angle in [−5°, 5°] about the crop's centre (labels kept: a 5°
  roll is treated as noise, as in the paper);
- ``cutout``: with probability ½, one box of 10–60 px per side filled with a random colour;
- ``flip``: with probability ½, the image mirrored about its vertical axis and the action mirrored
  with it: ``dx' = F dx``, ``dR' = F dR F``, ``F = diag(−1, 1, 1)`` (:func:`flip_actions`; an
  action chunk's future poses are mirrored the same way).

Beyond the paper's set (``core.training.EXTRA_AUGMENTATIONS``: never in a study's grid or a default):

- ``zoom``: the window's side scaled by a factor in [1 − 0.15, 1 + 0.15] before it is resampled to
  ``crop × crop`` (objects look up to 13 % smaller or 18 % larger, labels kept, as for the
  rotation); the window's centre is drawn as the crop's is, kept inside the frame where the window
  fits (a window wider than the frame is centred, its edge pixels repeated).

Images may stack several steps' frames along the channels (``(B, 3h, …)``: a policy with
``history``): each sample's frames then get the same draw — one crop, one angle, one mirror, the same
jitter factors and the same box — so the frames differ only as the steps did.

Random numbers come from one CPU ``torch.Generator`` (so a seeded run is reproducible and its state
can be checkpointed) and are moved to the batch's device; the pixel work runs there.

Example::

    >>> import torch
    >>> aug = Augment(["crop", "flip"])
    >>> x, a = aug(torch.rand(4, 3, 240, 240), torch.zeros(4, 10), torch.Generator().manual_seed(0))
    >>> tuple(x.shape), tuple(a.shape)
    ((4, 3, 224, 224), (4, 10))
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from core.action import ACTION_DIM
from core.training import KNOWN_AUGMENTATIONS
from policy.chunk import POSE_DIM, flip_signs

NAMES = KNOWN_AUGMENTATIONS  # core.training: the names the API checks a job against
JITTER = 0.2
MAX_ROTATION_DEG = 5.0
ZOOM = 0.15
CUTOUT_PX = (10, 60)


class AugmentationError(ValueError):
    """An unknown augmentation name."""


def check_names(names: Sequence[str]) -> tuple[str, ...]:
    """Validate augmentation names; returns them in canonical order."""
    names = tuple(names)
    unknown = [n for n in names if n not in NAMES]
    if unknown:
        raise AugmentationError(f"unknown augmentation {unknown}: choose from {list(NAMES)} (or none)")
    return tuple(n for n in NAMES if n in names)


def flip_actions(actions: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mirror action vectors ``(..., 10)``, or chunk targets ``(..., 10 + 9·(K − 1))`` (all of them,
    or those where ``mask`` is true)."""
    signs = flip_signs(actions.shape[-1]).to(device=actions.device, dtype=actions.dtype)
    if mask is None:
        return actions * signs
    return torch.where(mask.view(-1, 1), actions * signs, actions)


class Augment:
    """The augmentations named in ``names``, applied to ``(B, 3h, size, size)`` images in [0, 1]."""

    def __init__(self, names: Sequence[str] = (), crop: int = 224) -> None:
        self.names = check_names(names)
        self.crop = crop

    def __call__(self, images: torch.Tensor, actions: torch.Tensor, generator: torch.Generator):
        """``images (B, 3h, size, size)``, uint8 or float in [0, 1] → ``(float images (B, 3h, crop, crop),
        actions (B, 10) or chunk targets)``; the inputs are left untouched."""
        if actions.shape[-1] < ACTION_DIM or (actions.shape[-1] - ACTION_DIM) % POSE_DIM:
            raise ValueError(
                f"actions must be (B, {ACTION_DIM}) or chunk targets (B, {ACTION_DIM} + 9·(K − 1)), "
                f"got {tuple(actions.shape)}"
            )
        b, dev = images.shape[0], images.device

        def draw(*shape):  # uniform [0, 1) from the run's generator, on the batch's device
            return torch.rand(*shape, generator=generator).to(dev)

        span = images.shape[-1] - self.crop
        if "crop" in self.names:
            offsets = torch.floor(torch.rand(b, 2, generator=generator) * (span + 1)).clamp_(max=span)
        else:
            offsets = torch.full((b, 2), float(span // 2))
        if "rotate" in self.names or "zoom" in self.names:
            angles = (draw(b) * 2 - 1) * math.radians(MAX_ROTATION_DEG) if "rotate" in self.names else torch.zeros(b)
            scales = 1 + (draw(b) * 2 - 1) * ZOOM if "zoom" in self.names else torch.ones(b)
            centres = _window_centres(offsets.to(dev), scales.to(dev), images.shape[-1], self.crop)
            padding = "border" if "zoom" in self.names else "zeros"
            images = _warped_crop(_as_float(images), centres, angles.to(dev), scales.to(dev), self.crop, padding)
        else:
            # crop first: the rest then touches 224² pixels, and uint8 ones until here
            images = _as_float(_crop(images, offsets.long().tolist(), self.crop))
        if "flip" in self.names:
            # mirroring the crop at offset x equals cropping the mirrored frame at span − x: same distribution
            flip = draw(b) < 0.5
            idx = flip.nonzero().flatten()
            images[idx] = images[idx].flip(-1)
            actions = flip_actions(actions, flip)
        per_frame = images.shape[1] // 3  # a policy with history: its steps' frames, drawn alike
        frames = images.view(b * per_frame, 3, *images.shape[-2:])  # each step's frame alone
        if "jitter" in self.names:
            _jitter_(frames, (1 + (draw(b, 3) * 2 - 1) * JITTER).repeat_interleave(per_frame, 0))
        if "cutout" in self.names:
            _cutout_(frames, torch.rand(b, 8, generator=generator).repeat_interleave(per_frame, 0))
        return images, actions.clone()


def _as_float(images: torch.Tensor) -> torch.Tensor:
    return images.float().div_(255.0) if images.dtype == torch.uint8 else images.clone()


def _crop(images: torch.Tensor, offsets: list[list[int]], crop: int) -> torch.Tensor:
    """Per-sample integer windows, offsets ``[(x, y), …]``: one slice copy each (cheaper than a gather)."""
    out = images.new_empty((images.shape[0], images.shape[1], crop, crop))
    for i, (x, y) in enumerate(offsets):
        out[i].copy_(images[i, :, y : y + crop, x : x + crop])
    return out


def _window_centres(offsets: torch.Tensor, scales: torch.Tensor, size: int, crop: int) -> torch.Tensor:
    """Each window's centre in pixels ``(B, 2)``: the crop's offsets ``(B, 2)`` read as a fraction of
    their span, laid over the span a window of side ``crop · scale`` has in the frame (the crop's own
    centres at scale 1; the frame's centre for a window wider than it)."""
    span = size - crop
    u = offsets / span if span > 0 else torch.full_like(offsets, 0.5)
    side = (crop * scales).view(-1, 1)
    return side / 2 + u * (size - side).clamp(min=0) + (size - side).clamp(max=0) / 2


def _warped_crop(
    images: torch.Tensor, centres: torch.Tensor, angles: torch.Tensor, scales: torch.Tensor, crop: int, padding: str
) -> torch.Tensor:
    """Crop, rotation and zoom in one resampling: the window of side ``crop · scale`` about
    ``centres`` (pixels), turned by ``angles``; output pixel centres map onto input pixel centres
    exactly at angle 0 and scale 1 (``align_corners=False``)."""
    size = images.shape[-1]
    k = crop * scales / size
    cos, sin = torch.cos(angles), torch.sin(angles)
    centre = 2 * centres / size - 1  # normalised
    theta = torch.stack(
        [torch.stack([k * cos, -k * sin, centre[:, 0]], 1), torch.stack([k * sin, k * cos, centre[:, 1]], 1)], 1
    )
    grid = F.affine_grid(theta.to(images.dtype), [images.shape[0], images.shape[1], crop, crop], align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode=padding, align_corners=False)


def _jitter_(images: torch.Tensor, factors: torch.Tensor) -> None:
    """In place: brightness, contrast, saturation (factors ``(B, 3)``) as torchvision defines them, with
    brightness and contrast fused into one affine map (one clamp at the end instead of one per step: the
    difference is confined to pixels that brightness pushed past white)."""
    b, c, s = (factors[:, i].view(-1, 1, 1, 1).to(images.dtype) for i in range(3))
    mean = _gray(images).mean((1, 2), keepdim=True).unsqueeze(1)  # per-image mean luminance
    images.mul_(b * c).add_((1 - c) * b * mean)
    gray = _gray(images).unsqueeze(1)
    images.mul_(s).add_(gray * (1 - s)).clamp_(0, 1)


def _gray(images: torch.Tensor) -> torch.Tensor:
    """ITU-R 601 luminance ``(B, H, W)`` (torchvision's weights); plain sums beat einsum/tensordot here,
    which copy the batch to move the channel axis."""
    return images[:, 0] * 0.299 + images[:, 1] * 0.587 + images[:, 2] * 0.114


def _cutout_(images: torch.Tensor, u: torch.Tensor) -> None:
    """In place: one box per sample with probability ½; ``u (B, 8)`` uniform: apply, w, h, x, y, r, g, b."""
    _, _, h, w = images.shape
    lo, hi = CUTOUT_PX
    for i, (apply, uw, uh, ux, uy, *rgb) in enumerate(u.tolist()):
        if apply >= 0.5:
            continue
        bw, bh = lo + int(uw * (hi - lo + 1)), lo + int(uh * (hi - lo + 1))
        x0, y0 = int(ux * (w - bw + 1)), int(uy * (h - bh + 1))
        colour = torch.tensor(rgb, dtype=images.dtype, device=images.device).view(3, 1, 1)
        images[i, :, y0 : y0 + bh, x0 : x0 + bw] = colour
