"""Several trained policies acting as one: each step, the mean of their actions.

Trainings of one recipe on one dataset differ in closed loop far more than their offline figures do
(docs/benchmarks.md: 12, 20 and 22 successes in 50 from the same recipe). Averaging the members'
actions at run time is the classic cure for that variance. Each step, every member sees the frame
(with its own history and action-chunk ensemble, as it would alone). The ensemble then acts on:

- the mean translation, in metres: each member's translation is scaled by its own step length
  (``median_metric_step_m / median_step_norm``) and the mean expressed in the first member's units,
  so members trained on different datasets (DAgger's rounds, each with its own corrections) act as
  one; the ensemble's config keeps the first member's normalisation;
- the mean of the 6D rotations, made orthonormal again (Gram–Schmidt, as one policy's are);
- the mean probability that the gripper is closed.

Members must agree on the task and the action layout; a member whose normalisation has no metric
step (labels of unknown scale) must share the others' normalisation exactly, since its units cannot
be related to theirs. Anything else is refused with :class:`EnsembleMismatch`.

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

SHARED = ("median_step_norm", "median_metric_step_m")  # the translation's normalisation (the first member's is kept)


class EnsembleMismatch(ValueError):
    """Members that cannot act as one (another task or action layout, or translations of unrelatable units)."""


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
        self.members = list(members)
        # each member's translation into the first member's units (1 where they share one normalisation)
        units = [_unit(m.config) for m in self.members]
        if all(u is not None for u in units):
            scales = [u / units[0] for u in units]
        else:
            for m in self.members[1:]:
                for key in SHARED:
                    a, b = first.get(key), m.config.get(key)
                    if (a is None) != (b is None) or (a is not None and not math.isclose(a, b, rel_tol=1e-6)):
                        raise EnsembleMismatch(
                            f"members disagree on {key} ({a} and {b}) and not every one has a metric step "
                            "(median_metric_step_m), so their translations cannot be put in one unit; "
                            "train them on the same dataset or on labels of known scale"
                        )
            scales = [1.0] * len(self.members)
        self.scales = np.array(scales, dtype=np.float32)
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

    def _combined(self, actions: np.ndarray) -> np.ndarray:
        """``(K, …, 10)``: the members' actions → their combination, translations in one unit."""
        actions = np.array(actions, dtype=np.float32)
        actions[..., :3] *= self.scales.reshape((-1,) + (1,) * (actions.ndim - 1))
        return combine_actions(actions)

    def predict(self, image_rgb_uint8: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame → the members' combined action ``(10,)``."""
        return self._combined(np.stack([m.predict(image_rgb_uint8) for m in self.members]))

    def predict_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """Each frame's combined action ``(B, 10)`` (with history: one episode's consecutive steps)."""
        return self._combined(np.stack([m.predict_batch(images) for m in self.members]))

    def reset(self) -> None:
        for m in self.members:
            m.reset()


def _unit(config: dict) -> float | None:
    """A member's step length per normalised unit of translation (metres), or None without a metric step."""
    metric, norm = config.get("median_metric_step_m"), config.get("median_step_norm")
    return float(metric) / float(norm) if metric and norm else None


def load_ensemble(
    paths: Sequence[str | os.PathLike], task: str | None = None, device: str = "cpu", test_crops: int = 1
) -> EnsemblePolicy:
    """Checkpoint folders (each refused for another task or layout, as ``load_policy``) as one policy;
    ``test_crops``: each member acts on its crops' mean action (``load_policy``)."""
    _check_count(len(paths))  # before any checkpoint is loaded
    return EnsemblePolicy([load_policy(p, task=task, device=device, test_crops=test_crops) for p in paths])
