"""Several trained policies acting as one: each step, the mean of their actions.

Trainings of one recipe on one dataset differ in closed loop far more than their offline figures do
(docs/benchmarks.md: 12, 20 and 22 successes in 50 from the same recipe). Averaging the members'
actions at run time is the classic cure for that variance. Each step, every member sees the frame
(with its own history and action-chunk ensemble, as it would alone). The ensemble then acts on:

- the mean translation (the members must share one normalisation, so their units agree);
- the mean of the 6D rotations, made orthonormal again (Gram–Schmidt, as one policy's are);
- the mean probability that the gripper is closed.

Members must agree on the task, the action layout and the translation's normalisation (median
normalised and metric step); anything else is refused with :class:`EnsembleMismatch`.

Example::

    >>> policy = load_ensemble(["runs/push-seed1", "runs/push-seed2"], task="push")  # doctest: +SKIP
    >>> policy.predict(frame_rgb).shape                                               # doctest: +SKIP
    (10,)
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from core.action import MAX_ENSEMBLE_MEMBERS
from policy.runtime import LoadedPolicy, combine_actions, load_policy

SHARED = ("median_step_norm", "median_metric_step_m")  # the translation's units: the members' must agree


class EnsembleMismatch(ValueError):
    """Members that cannot act as one (another task, action layout or translation normalisation)."""


def _check_count(n: int) -> None:
    if not n:
        raise EnsembleMismatch("an ensemble needs at least one member")
    if n > MAX_ENSEMBLE_MEMBERS:
        raise EnsembleMismatch(f"an ensemble has at most {MAX_ENSEMBLE_MEMBERS} members, not {n}")


class EnsemblePolicy:
    """Loaded policies acting as one (see the module doc); ``config`` as a single policy's."""

    def __init__(self, members: Sequence[LoadedPolicy]) -> None:
        _check_count(len(members))
        first = members[0].config
        for m in members[1:]:
            c = m.config
            for key in ("task", "action_layout"):
                if c.get(key) != first.get(key):
                    raise EnsembleMismatch(
                        f"members disagree on {key}: {first.get(key)!r} ({first.get('path')}) and "
                        f"{c.get(key)!r} ({c.get('path')})"
                    )
            for key in SHARED:
                a, b = first.get(key), c.get(key)
                if (a is None) != (b is None) or (a is not None and not math.isclose(a, b, rel_tol=1e-6)):
                    raise EnsembleMismatch(
                        f"members disagree on {key} ({a} and {b}): their translations are in different "
                        "units; train them on the same dataset"
                    )
        self.members = list(members)
        self.history = max(m.history for m in self.members)
        self.config = {
            **{k: first.get(k) for k in ("task", "action_layout", "action_dim", *SHARED)},
            "kind": "ensemble",
            "model": "ensemble of " + ", ".join(str(m.config.get("model")) for m in self.members),
            "members": [m.config.get("path") for m in self.members],
            "history": self.history,
            "test_crops": first.get("test_crops", 1),
            "snapshot_id": first.get("snapshot_id"),
            "snapshot_hash": first.get("snapshot_hash"),
        }

    def predict(self, image_rgb_uint8: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame → the members' combined action ``(10,)``."""
        return combine_actions(np.stack([m.predict(image_rgb_uint8) for m in self.members]))

    def predict_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """Each frame's combined action ``(B, 10)`` (with history: one episode's consecutive steps)."""
        return combine_actions(np.stack([m.predict_batch(images) for m in self.members]))

    def reset(self) -> None:
        for m in self.members:
            m.reset()


def load_ensemble(
    paths: Sequence[str | os.PathLike], task: str | None = None, device: str = "cpu", test_crops: int = 1
) -> EnsemblePolicy:
    """Checkpoint folders (each refused for another task or layout, as ``load_policy``) as one policy;
    ``test_crops``: each member acts on its crops' mean action (``load_policy``)."""
    _check_count(len(paths))  # before any checkpoint is loaded
    return EnsemblePolicy([load_policy(p, task=task, device=device, test_crops=test_crops) for p in paths])
