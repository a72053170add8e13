"""Action chunks: the next ``K`` poses, each relative to the current frame, and their temporal ensemble.

A policy with ``chunk = K > 1`` predicts, besides the action (the motion to the next control step,
core.action's layout), where the camera will be 2, 3, …, K steps ahead, each pose in the current
camera frame: ``[t(3), rot6d(6)]`` per step, translations in the action's normalised units. It is
trained on the demonstration's own future (:func:`future_poses`; beyond the end of a demonstration
the tool stays where it ended). At run time :class:`TemporalEnsemble` averages, for the step about
to be taken, what each of the last K predictions said about it (ACT: Zhao et al., "Learning
Fine-Grained Bimanual Manipulation with Low-Cost Hardware", 2023): a prediction made ``j`` steps ago
says the step from pose ``P_j`` to ``P_{j+1}`` is ``P_j⁻¹ P_{j+1}``.

A training target row is ``[action (10), pose_2 (9), …, pose_K (9)]``: :func:`target_width`.

Example::

    >>> import numpy as np
    >>> step = np.array([[0.1, 0, 0, 1, 0, 0, 0, 1, 0, 1]] * 3)   # three steps of 0.1 along x
    >>> future_poses(step, 3)[0, :, 0].astype(float).round(3).tolist()        # 2 and 3 steps ahead of step 0
    [0.2, 0.3]
    >>> future_poses(step, 3)[2, :, 0].astype(float).round(3).tolist()        # the last step: the tool stays
    [0.1, 0.1]
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from core.action import ACTION_DIM, GRIPPER, ROTATION_6D, TRANSLATION, flip_vectors
from core.geometry import apply_motion, matrix_from_rot6d, relative_motion, rot6d_from_matrix

POSE_DIM = 9  # a future pose: translation (3) and rotation (6D)
# a mirrored image mirrors every future pose as it mirrors the action's motion (core.action.flip_vectors)
ACTION_FLIP_SIGNS = flip_vectors(np.ones(ACTION_DIM))


class ChunkError(ValueError):
    """A chunk length or a target that does not fit."""


def target_width(chunk: int) -> int:
    """Columns of a training target for chunk length ``chunk``."""
    if chunk < 1:
        raise ChunkError(f"chunk must be at least 1 (1: the action alone), got {chunk}")
    return ACTION_DIM + POSE_DIM * (chunk - 1)


def future_poses(actions: np.ndarray, chunk: int) -> np.ndarray:
    """``(N, chunk - 1, 9)``: for each step t of one episode's actions ``(N, 10)``, the poses
    2 … ``chunk`` steps ahead in camera frame t (composed from the actions, held at the episode's end)."""
    actions = np.asarray(actions, dtype=np.float64)
    n = len(actions)
    out = np.zeros((n, max(chunk - 1, 0), POSE_DIM), dtype=np.float32)
    if chunk < 2 or n == 0:
        return out
    dR = matrix_from_rot6d(actions[:, ROTATION_6D])
    dx = actions[:, TRANSLATION]
    for t in range(n):
        R, c = dR[t], dx[t]  # pose of step t+1 in frame t
        for i in range(chunk - 1):
            k = t + 1 + i
            if k < n:  # one more step: pose_{k+1} = pose_k ∘ motion_k
                R, c = apply_motion(R, c, dx[k], dR[k])
            out[t, i, :3] = c
            out[t, i, 3:] = rot6d_from_matrix(R)
    return out


def chunk_targets(actions: np.ndarray, chunk: int) -> np.ndarray:
    """One episode's training targets ``(N, target_width(chunk))``: each action and its future poses."""
    futures = future_poses(actions, chunk).reshape(len(actions), -1)
    return np.concatenate([np.asarray(actions, dtype=np.float32), futures], 1)


def flip_signs(width: int) -> torch.Tensor:
    """The mirror's signs for a target row of ``width`` columns (the action's, then each pose's)."""
    extra = width - ACTION_DIM
    if extra < 0 or extra % POSE_DIM:
        raise ChunkError(f"a target row has {ACTION_DIM} + 9·(chunk − 1) columns, got {width}")
    poses = np.tile(ACTION_FLIP_SIGNS[:POSE_DIM], extra // POSE_DIM)
    return torch.from_numpy(np.concatenate([ACTION_FLIP_SIGNS, poses])).float()


def _pose(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, c)`` of a pose row ``[t (3), rot6d (6)]``."""
    return matrix_from_rot6d(v[3:9]), np.asarray(v[:3], dtype=float)


class TemporalEnsemble:
    """The step to take now, averaged over the last ``chunk`` predictions (newest weighted 1, one
    ``j`` steps old ``exp(−decay·j)``); the gripper is the newest prediction's."""

    def __init__(self, chunk: int, decay: float = 0.5) -> None:
        self.chunk, self.decay = chunk, decay
        self.history: deque[np.ndarray] = deque(maxlen=chunk)  # each: (chunk, 9) poses P_1 … P_K

    def reset(self) -> None:
        self.history.clear()

    def __call__(self, action: np.ndarray, future: np.ndarray) -> np.ndarray:
        """``action (10,)`` and ``future (chunk − 1, 9)`` of the newest prediction → the action to take."""
        poses = np.concatenate([np.asarray(action)[None, :POSE_DIM], np.asarray(future).reshape(-1, POSE_DIM)])
        self.history.appendleft(poses)
        steps, weights = [], []
        for age, p in enumerate(self.history):  # age 0: now; a prediction `age` steps old covers P_age → P_age+1
            if age == 0:
                R0, c0 = np.eye(3), np.zeros(3)
            else:
                R0, c0 = _pose(p[age - 1])
            dx, dR = relative_motion(R0, c0, *_pose(p[age]))
            steps.append(np.concatenate([dx, rot6d_from_matrix(dR)]))
            weights.append(np.exp(-self.decay * age))
        w = np.asarray(weights)[:, None] / np.sum(weights)
        mean = (np.asarray(steps) * w).sum(0)
        out = np.asarray(action, dtype=np.float32).copy()
        out[TRANSLATION] = mean[:3]
        out[ROTATION_6D] = rot6d_from_matrix(matrix_from_rot6d(mean[3:]))
        out[GRIPPER] = action[GRIPPER]
        return out
