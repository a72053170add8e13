"""The action that demonstrations, policies, the simulator and the robot share (DESIGN.md).

The action at step t is the tool camera's motion from frame t to t+1 in camera frame t, plus the
gripper state at t+1 (1 closed, 0 open). As a vector it is laid out ``[dx(3), rot6d(6), gripper]``
(:data:`ACTION_LAYOUT`); a policy predicts ``dx`` normalised by the trajectory's scale, and the
controller scales it back to metres by a step length.

A horizontally mirrored image (about its vertical axis) sees the mirrored action: with
``F = diag(-1, 1, 1)``, ``dx' = F dx`` and ``dR' = F dR F`` (the gripper is unchanged).

Example::

    >>> import numpy as np
    >>> a = Action(dx=np.array([0.01, 0.0, 0.02]), gripper=1)
    >>> v = a.to_vector(); v.shape
    (10,)
    >>> Action.from_vector(flip_vectors(flip_vectors(v))).gripper
    1
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.geometry import matrix_from_rot6d, relative_motion, rot6d_from_matrix

# names of the action vector's entries, in order: the contract between datasets, policies and robots
ACTION_LAYOUT: tuple[str, ...] = ("dx", "dy", "dz", "r11", "r21", "r31", "r12", "r22", "r32", "gripper")
ACTION_DIM = len(ACTION_LAYOUT)
# at most this many policies act as one (policy.ensemble): each runs its net every control step, and
# more would not keep 10 Hz on a CPU; the server, the controller and the policy package check it
MAX_ENSEMBLE_MEMBERS = 8
# a policy may act on the mean of its actions for several crops of each frame (policy.runtime's
# test-time crops): 1 the centre alone (as trained), 5 the centre and the four corners, 9 a 3×3 grid
TEST_CROPS = (1, 5, 9)
TRANSLATION = slice(0, 3)
ROTATION_6D = slice(3, 9)
GRIPPER = 9

FLIP = np.diag([-1.0, 1.0, 1.0])


@dataclass
class Action:
    """One step: translation (metres, or normalised for a policy), rotation, gripper at t+1."""

    dx: np.ndarray  # in the current camera frame
    dR: np.ndarray = field(default_factory=lambda: np.eye(3))
    gripper: int = 0  # 1 closed, 0 open

    @classmethod
    def from_vector(cls, v: np.ndarray, gripper_threshold: float = 0.5) -> Action:
        """From ``[dx(3), rot6d(6), gripper]``; the rotation is made orthonormal by Gram–Schmidt."""
        v = np.asarray(v, dtype=float)
        if v.shape != (ACTION_DIM,):
            raise ValueError(f"an action vector has {ACTION_DIM} entries {ACTION_LAYOUT}, got shape {v.shape}")
        return cls(
            dx=v[TRANSLATION].copy(), dR=matrix_from_rot6d(v[ROTATION_6D]), gripper=int(v[GRIPPER] >= gripper_threshold)
        )

    def to_vector(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.dx, dtype=float), rot6d_from_matrix(self.dR), [float(self.gripper)]])


def flip_action(dx: np.ndarray, dR: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The motion seen in a horizontally mirrored image: ``F dx`` and ``F dR F``."""
    return FLIP @ dx, FLIP @ dR @ FLIP


def flip_vectors(v: np.ndarray) -> np.ndarray:
    """:func:`flip_action` on action vectors ``(..., 10)``, computed on the 6D entries directly.

    With ``F = diag(-1, 1, 1)``, ``F dR F`` negates the entries whose row and column indices
    differ in being 0: (r21, r31) of the first column and r12 of the second.
    """
    v = np.array(v, dtype=float, copy=True)
    v[..., 0] *= -1  # dx
    # 6D = [r11, r21, r31, r12, r22, r32] at offsets 3..8
    v[..., 4] *= -1  # r21
    v[..., 5] *= -1  # r31
    v[..., 6] *= -1  # r12
    return v


@dataclass
class Actions:
    """Per-step actions of one trajectory segment, translations divided by ``scale``."""

    dx: np.ndarray  # (N, 3), normalised
    rot6d: np.ndarray  # (N, 6)
    scale: float  # metric step = dx * scale (in the trajectory's units)


def actions_from_poses(R: np.ndarray, c: np.ndarray) -> Actions:
    """Actions between consecutive poses ``R (N+1,3,3)``, ``c (N+1,3)``.

    The scale is the largest step norm (as the original code did), so normalised steps lie in
    the unit ball; it is stored so metric motion can be recovered when the true scale is known.
    """
    dxs, dRs = [], []
    for t in range(len(c) - 1):
        dx, dR = relative_motion(R[t], c[t], R[t + 1], c[t + 1])
        dxs.append(dx)
        dRs.append(dR)
    dx = np.array(dxs).reshape(-1, 3)
    norms = np.linalg.norm(dx, axis=1)
    scale = float(norms.max()) if len(norms) and norms.max() > 0 else 1.0
    return Actions(dx=dx / scale, rot6d=rot6d_from_matrix(np.array(dRs).reshape(-1, 3, 3)), scale=scale)
