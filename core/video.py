"""Reading demonstration videos with PyAV: probing and decoding frames.

The one module of ``core`` beyond NumPy: the API probes an upload before accepting it and the
pipeline decodes it, and both must read a video the same way (rotation from the display matrix).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import av
import numpy as np


class VideoError(ValueError):
    """The file cannot be used as a demonstration video; the message says why."""


@dataclass
class VideoInfo:
    container: str
    codec: str
    width: int
    height: int
    fps: float
    duration_s: float
    frames: int | None
    rotation: int  # degrees clockwise that a player applies (phones record sideways)

    def to_json(self) -> dict:
        return asdict(self)


def probe(path: Path | str, decode_one: bool = False) -> VideoInfo:
    """Container, codec, size, rate, duration and rotation; ``decode_one`` also decodes a frame
    (a header can look fine over corrupt data)."""
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise VideoError("the file has no video stream")
            s = c.streams.video[0]
            cc = s.codec_context
            fps = float(s.average_rate or s.guessed_rate or 0)
            if s.duration is not None and s.time_base is not None:
                duration = float(s.duration * s.time_base)
            elif c.duration is not None:
                duration = c.duration / av.time_base
            else:
                duration = 0.0
            rotation = _rotation(s)
            if decode_one or rotation is None:
                try:
                    first = next(c.decode(s))
                except StopIteration as e:
                    raise VideoError("the video stream holds no frames") from e
                if rotation is None:
                    rotation = _frame_rotation(first)
            return VideoInfo(
                container=c.format.name,
                codec=cc.name,
                width=cc.width,
                height=cc.height,
                fps=fps,
                duration_s=duration,
                frames=s.frames or None,
                rotation=rotation,
            )
    except VideoError:
        raise
    except av.error.FFmpegError as e:
        # FFmpeg's own message names server paths and errno codes: not for the person uploading
        raise VideoError("it is corrupt, cut short, or not a video at all") from e


def _rotation(stream) -> int | None:
    """Display rotation in degrees clockwise from an old-style ``rotate`` tag; None: read the
    display matrix from a decoded frame (phones store rotation instead of turning pixels)."""
    try:
        rot = stream.metadata.get("rotate")
        return int(rot) % 360 if rot is not None else None
    except (TypeError, ValueError):
        return None


def _frame_rotation(frame) -> int:
    """Clockwise degrees a player turns this frame, snapped to a quarter turn. PyAV reports the
    display matrix counter-clockwise, FFmpeg's convention."""
    ccw = getattr(frame, "rotation", 0) or 0
    return int(90 * round(-float(ccw) / 90)) % 360


def frames(path: Path | str, every: int = 1) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(index, presentation time in s, RGB image)`` for every ``every``-th decoded frame."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        for i, f in enumerate(c.decode(s)):
            if i % every == 0:
                stamp = float(f.pts * f.time_base) if f.pts is not None else i / float(s.average_rate or 30)
                yield i, stamp, f.to_ndarray(format="rgb24")
