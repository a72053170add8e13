"""Steps of a snapshot's episodes as training batches: frames (uint8, small) and their actions.

Batches are drawn with replacement from one seeded generator, so a run has no epoch state to
checkpoint beyond that generator. Decoded frames are cached in memory up to ``cache_bytes``.

Example::

    >>> steps = SnapshotSteps(snapshot.select("train"))             # doctest: +SKIP
    >>> frames, actions = steps.batch(steps.sample(16, generator))   # doctest: +SKIP
    >>> frames.dtype, tuple(frames.shape)                            # doctest: +SKIP
    (torch.uint8, (16, 3, 240, 240))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from policy.preprocess import Preprocess
from policy.snapshot import Episode


class SnapshotSteps:
    """Every (episode, frame) of ``episodes``; ``ground_truth`` reads the simulator's labels."""

    def __init__(
        self,
        episodes: Sequence[Episode],
        preprocess: Preprocess = Preprocess(),
        ground_truth: bool = False,
        cache_bytes: int = 4 << 30,
    ) -> None:
        self.episodes = list(episodes)
        self.preprocess = preprocess
        self.index = np.array([(i, t) for i, ep in enumerate(self.episodes) for t in range(ep.steps)], dtype=np.int64)
        self.actions = torch.from_numpy(np.concatenate([ep.actions(ground_truth) for ep in self.episodes]))
        self.episode_of = torch.from_numpy(self.index[:, 0].copy())
        self._cache: dict[int, np.ndarray] = {}
        self._cache_left = cache_bytes

    def __len__(self) -> int:
        return len(self.index)

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(len(self), (n,), generator=generator)

    def frame(self, i: int) -> np.ndarray:
        """Step ``i``'s small frame, RGB uint8 ``(size, size, 3)``."""
        if i in self._cache:
            return self._cache[i]
        e, t = self.index[i]
        frame = self.preprocess.small(self.episodes[e].frame(int(t)))
        if self._cache_left >= frame.nbytes:
            self._cache[i] = frame
            self._cache_left -= frame.nbytes
        return frame

    def batch(self, indices: torch.Tensor | Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """``(frames uint8 (B, 3, size, size), actions float32 (B, 10))``."""
        idx = [int(i) for i in indices]
        frames = torch.from_numpy(np.stack([self.frame(i) for i in idx])).permute(0, 3, 1, 2).contiguous()
        return frames, self.actions[idx]
