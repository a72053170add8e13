"""Frame sizes and the pixel maps between a demo's full-resolution frames and the small ones.

The pipeline samples frames at full resolution (``frames/full``, upright as the phone showed them)
and squashes a copy of each, without cropping, to ``SMALL × SMALL`` (``frames/small``): the frames
that the finger detector and the policies see (the paper trains on 224 crops of 240×240 frames).
Pixel centres sit at integers, so a point maps by ``u_small = (u + 0.5) · SMALL / width − 0.5``
(likewise for v) and back by the inverse.

Example::

    >>> to_small(319.5, 239.5, (640, 480))
    (119.75, 119.75)
"""

from __future__ import annotations

SMALL = 240
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"})


def to_small(u: float, v: float, size: tuple[int, int]) -> tuple[float, float]:
    """A point of a ``size = (width, height)`` frame in the small frame's pixels."""
    w, h = size
    return (u + 0.5) * SMALL / w - 0.5, (v + 0.5) * SMALL / h - 0.5


def from_small(u: float, v: float, size: tuple[int, int]) -> tuple[float, float]:
    """A point of the small frame in the pixels of a ``size = (width, height)`` frame."""
    w, h = size
    return (u + 0.5) * w / SMALL - 0.5, (v + 0.5) * h / SMALL - 0.5
