"""Frame sources for the pipeline: a video (decoded by ``core.video``) or a folder of images."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from core.frames import IMAGE_SUFFIXES
from core.video import frames


def image_names(folder: Path) -> list[str]:
    """Image files of ``folder`` in sorted file-name order (the sequence order)."""
    return sorted(p.name for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def frame_source(source: Path) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(index, stamp, RGB image)`` for every frame of a video, or every image of a folder."""
    source = Path(source)
    if source.is_dir():
        for i, name in enumerate(image_names(source)):
            yield i, float(i), cv2.imread(str(source / name))[..., ::-1]
    else:
        yield from frames(source)


@dataclass
class SampledFrame:
    name: str  # file name under the output folder
    index: int  # decoded frame index
    stamp: float  # presentation time, seconds


def write_frames(path: Path | str, out_dir: Path | str, every: int = 1, quality: int = 95) -> list[SampledFrame]:
    """Decode every ``every``-th frame to ``out_dir/<index>.jpg`` (full resolution)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for i, stamp, img in frames(path, every):
        name = f"{i:06d}.jpg"
        cv2.imwrite(str(out / name), img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        written.append(SampledFrame(name, i, stamp))
    return written
