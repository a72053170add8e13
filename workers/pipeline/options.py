"""The pipeline's options: every default stated once, here.

Built from the service's settings (``DEMOAT_FRAMES_FPS``, ``DEMOAT_SIFT_UPSAMPLE``,
``DEMOAT_SFM_MAPPER``; unset means this default) for stored demos, or from ``demoat reconstruct``'s
flags offline.

Example::

    opts = PipelineOptions.from_settings(get_settings())
    opts.frames_fps   # 10.0 unless DEMOAT_FRAMES_FPS says otherwise
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

MAPPERS = ("incremental", "global")


@dataclass(frozen=True)
class PipelineOptions:
    frames_fps: float = 10.0  # frames sampled per second of video for reconstruction
    mapper: str = "incremental"  # COLMAP's incremental or global mapper (docs/benchmarks.md compares them)
    max_num_features: int = 4096  # SIFT features per frame
    # SIFT on frames upsampled ×2 first (COLMAP's default): about 3× the reconstruction time for finer
    # trajectories on small frames; off by default (docs/benchmarks.md has both)
    upsample: bool = False
    # COLMAP's threads (-1: every core). A run is repeatable only single-threaded: with several
    # threads the mapper's results vary with the threads' timing, more so on a loaded machine
    threads: int = -1

    def __post_init__(self) -> None:
        if self.mapper not in MAPPERS:
            raise ValueError(f"mapper must be one of {', '.join(MAPPERS)}, not {self.mapper!r}")
        if not self.frames_fps > 0:
            raise ValueError(f"frames_fps must be positive, not {self.frames_fps}")
        if self.threads == 0 or self.threads < -1:
            raise ValueError(f"threads must be -1 (every core) or a positive count, not {self.threads}")

    @classmethod
    def from_settings(cls, settings: Any) -> PipelineOptions:
        """The defaults, overridden by whichever pipeline settings are set."""
        given = {"frames_fps": settings.frames_fps, "upsample": settings.sift_upsample, "mapper": settings.sfm_mapper}
        return replace(cls(), **{k: v for k, v in given.items() if v is not None})
