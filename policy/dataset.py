"""Steps of a snapshot's episodes as training batches: frames (uint8, small) and their actions.

Batches are drawn with replacement from one seeded generator, so a run has no epoch state to
checkpoint beyond that generator. Decoded frames are cached in memory up to ``cache_bytes``.

Example::

    >>> steps = SnapshotSteps(snapshot.select("train"))             # doctest: +SKIP
    >>> frames, actions = steps.batch(steps.sample(16, generator))   # doctest: +SKIP
    >>> frames.dtype, tuple(frames.shape)                            # doctest: +SKIP
    (torch.uint8, (16, 3, 240, 240))

With ``preprocess.history = h`` each step's frames come with the ``h − 1`` before it: ``(16, 3h, 240, 240)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from core.action import GRIPPER, ROTATION_6D, TRANSLATION
from core.geometry import matrix_from_rot6d
from core.training import IDLE_STEPS
from policy.chunk import chunk_targets
from policy.preprocess import Preprocess
from policy.snapshot import Episode


def moving_steps(actions: np.ndarray, min_step_norm: float, min_rotation_deg: float = 1.0) -> np.ndarray:
    """Which of one episode's steps ``(N, 10)`` move: the tool translates by at least
    ``min_step_norm`` (normalised), turns by at least ``min_rotation_deg``, or the gripper changes.

    The others are a demonstrator's pauses and tremor: the same image then carries "stay" in one
    step and "go" in the next, and a regression learns to hesitate where the demonstration paused.
    """
    norm = np.linalg.norm(actions[:, TRANSLATION], axis=1)
    trace = np.trace(matrix_from_rot6d(actions[:, ROTATION_6D]), axis1=-2, axis2=-1)
    turning = np.degrees(np.arccos(np.clip((trace - 1) / 2, -1, 1))) >= min_rotation_deg
    gripper = actions[:, GRIPPER]
    changing = np.concatenate([[False], gripper[1:] != gripper[:-1]])
    return (norm >= min_step_norm) | turning | changing


class SnapshotSteps:
    """Every (episode, frame) of ``episodes``; ``ground_truth`` reads the simulator's labels.

    ``min_step_norm > 0`` leaves out the idle steps (:func:`moving_steps`) — and an episode's
    ``unimitated`` steps count as idle whatever ``min_step_norm`` — or with ``idle="gripper"``
    keeps them for the gripper head alone (``moving`` says which steps the motion terms learn from:
    a grasp's pause is when the fingers close, and a policy that never saw it may open them again);
    ``chunk > 1`` makes each
    step's target its action and the poses 2 … ``chunk`` steps ahead (:func:`policy.chunk.chunk_targets`,
    composed from the whole episode, idle steps included).
    """

    def __init__(
        self,
        episodes: Sequence[Episode],
        preprocess: Preprocess = Preprocess(),
        ground_truth: bool = False,
        cache_bytes: int = 4 << 30,
        min_step_norm: float = 0.0,
        chunk: int = 1,
        idle: str = "drop",
    ) -> None:
        if idle not in IDLE_STEPS:
            raise ValueError(f"idle steps {idle!r}: use one of {list(IDLE_STEPS)}")
        self.episodes = list(episodes)
        self.preprocess = preprocess
        index, actions, moving = [], [], []
        for i, ep in enumerate(self.episodes):
            a = ep.actions(ground_truth)
            move = moving_steps(a, min_step_norm) if min_step_norm > 0 else np.ones(len(a), bool)
            move[list(ep.unimitated)] = False  # a slip: its frames seen, its motion not learnt
            keep = move if idle == "drop" else np.ones(len(a), bool)
            index += [(i, t) for t in np.flatnonzero(keep)]
            actions.append((chunk_targets(a, chunk) if chunk > 1 else a)[keep])
            moving.append(move[keep])
        self.index = np.array(index, dtype=np.int64).reshape(-1, 2)
        self.actions = torch.from_numpy(np.concatenate(actions))
        self.moving = torch.from_numpy(np.concatenate(moving))  # (steps,) bool: the motion terms learn here
        self.all_moving = bool(self.moving.all())  # then the loss needs no mask
        self.episode_of = torch.from_numpy(self.index[:, 0].copy())
        self._cache: dict[tuple[int, int], np.ndarray] = {}  # (episode, step) → small frame
        self._cache_left = cache_bytes

    def __len__(self) -> int:
        return len(self.index)

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(len(self), (n,), generator=generator)

    def frame(self, i: int) -> np.ndarray:
        """Step ``i``'s small frame, RGB uint8 ``(size, size, 3)``."""
        e, t = self.index[i]
        return self._small(int(e), int(t))

    def inputs(self, i: int) -> np.ndarray:
        """Step ``i``'s frames as the network sees them: ``(size, size, 3h)`` uint8, the ``history``
        steps up to it, oldest first (an episode's first frame standing in for the past before it,
        as :meth:`policy.preprocess.Preprocess.stack` does; idle steps left out of training still
        show as the past of the steps after them)."""
        e, t = (int(v) for v in self.index[i])
        h = self.preprocess.history
        if h == 1:
            return self._small(e, t)
        return np.concatenate([self._small(e, max(t - k, 0)) for k in range(h - 1, -1, -1)], axis=2)

    def _small(self, e: int, t: int) -> np.ndarray:
        key = (e, t)
        if key in self._cache:
            return self._cache[key]
        frame = self.preprocess.small(self.episodes[e].frame(t))
        if self._cache_left >= frame.nbytes:
            self._cache[key] = frame
            self._cache_left -= frame.nbytes
        return frame

    def batch(self, indices: torch.Tensor | Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """``(frames uint8 (B, 3h, size, size), actions float32 (B, 10))`` (chunk targets: wider)."""
        idx = [int(i) for i in indices]
        frames = torch.from_numpy(np.stack([self.inputs(i) for i in idx])).permute(0, 3, 1, 2).contiguous()
        return frames, self.actions[idx]
