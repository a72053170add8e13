"""Policies the controller runs: any object with ``predict(image) -> (10,)`` and a ``config`` dict.

A trained checkpoint comes through ``policy.runtime.load_policy`` (imported only when a checkpoint
is asked for, so the controller runs without torch). Two policies of our own test the loop:

- :class:`ReplayPolicy`, an oracle: a recorded demonstration's ground-truth actions at the control
  rate (the motion between the video frames a control step spans), ignoring the image. It is the
  ceiling every learnt policy is measured under.
- :class:`ConstantPolicy`: the same action every step.

Example::

    oracle = ReplayPolicy.from_episode("episodes/push_000011", rate_hz=10)
    oracle.config["median_step_m"]      # the step length that turns its outputs back into metres
    oracle.predict(image)               # [dx/L (3), rot6d (6), gripper]
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from core.action import ACTION_DIM, ACTION_LAYOUT
from core.geometry import relative_motion, rot6d_from_matrix
from core.trajectory import read_tum


@runtime_checkable
class Policy(Protocol):
    config: dict[str, Any]

    def predict(self, image: np.ndarray) -> np.ndarray: ...


class PolicyMismatch(ValueError):
    """A policy that does not fit the deployment (action layout, task)."""


def check_policy(policy: Policy, task: str | None) -> None:
    """Refuse a policy whose action layout or task does not match."""
    layout = tuple(policy.config.get("action_layout", ()))
    if layout != ACTION_LAYOUT:
        raise PolicyMismatch(f"policy's action layout {list(layout)} is not {list(ACTION_LAYOUT)}")
    ptask = policy.config.get("task")
    if task is not None and ptask is not None and ptask != task:
        raise PolicyMismatch(f"policy was trained for task {ptask!r}, the episode asks for {task!r}")


class ReplayPolicy:
    """A demonstration's ground-truth actions, one control step (``fps / rate`` frames) at a time."""

    def __init__(
        self,
        R: np.ndarray,
        c: np.ndarray,
        gripper: np.ndarray,
        *,
        task: str,
        seed: int | None = None,
        split: str = "train",
        source: str = "",
    ) -> None:
        self.R, self.c, self.gripper = R, c, gripper
        dx = np.array([relative_motion(R[t], c[t], R[t + 1], c[t + 1])[0] for t in range(len(c) - 1)])
        # normalise by the largest step, as datasets do; the step length undoes it exactly
        self.scale = float(np.linalg.norm(dx, axis=1).max()) if len(dx) else 1.0
        self.scale = self.scale if self.scale > 0 else 1.0
        self.t = 0
        self.start_pose = (R[0].copy(), c[0].copy())
        self.config: dict[str, Any] = {
            "task": task,
            "action_layout": list(ACTION_LAYOUT),
            "median_step_m": self.scale,
            "kind": "replay",
            "source": source,
            "seed": seed,
            "split": split,
            "steps": len(c) - 1,
        }

    @classmethod
    def from_episode(cls, folder: str | Path, rate_hz: float = 10.0) -> ReplayPolicy:
        """From a recorded episode folder (``groundtruth.txt`` and ``meta.json``)."""
        folder = Path(folder)
        meta = json.loads((folder / "meta.json").read_text())
        gt = read_tum(folder / "groundtruth.txt")
        stride = max(1, round(meta["fps"] / rate_hz))
        idx = list(range(0, len(gt), stride))
        if idx[-1] != len(gt) - 1:  # the demonstration's last frames make a shorter final step
            idx.append(len(gt) - 1)
        gripper = np.array([f["gripper"] for f in meta["frames"]])
        return cls(
            gt.R[idx],
            gt.c[idx],
            gripper[idx],
            task=meta["task"],
            seed=meta.get("seed"),
            split=meta.get("split", "train"),
            source=str(folder),
        )

    def __len__(self) -> int:
        return len(self.c) - 1

    def reset(self) -> None:
        self.t = 0

    def predict(self, image: np.ndarray) -> np.ndarray:
        t = min(self.t, len(self) - 1)
        self.t += 1
        if self.t > len(self):  # past the end: stay still, gripper as it ended
            return np.concatenate([np.zeros(3), rot6d_from_matrix(np.eye(3)), [float(self.gripper[-1])]])
        dx, dR = relative_motion(self.R[t], self.c[t], self.R[t + 1], self.c[t + 1])
        return np.concatenate([dx / self.scale, rot6d_from_matrix(dR), [float(self.gripper[t + 1])]])


class ConstantPolicy:
    """The same action vector every step (tests, smoke runs)."""

    def __init__(
        self,
        action: np.ndarray | list[float],
        task: str | None = None,
        step_m: float = 0.01,
        action_layout: list[str] | None = None,
    ) -> None:
        self.action = np.asarray(action, dtype=float)
        if self.action.shape != (ACTION_DIM,):
            raise ValueError(f"a constant action has {ACTION_DIM} entries {list(ACTION_LAYOUT)}")
        self.config: dict[str, Any] = {
            "task": task,
            "action_layout": action_layout or list(ACTION_LAYOUT),
            "median_step_m": step_m,
            "kind": "constant",
        }

    def predict(self, image: np.ndarray) -> np.ndarray:
        return self.action.copy()


def _set_torch_threads(threads: int | None) -> None:
    if threads:
        import torch

        torch.set_num_threads(int(threads))


def load_checkpoint(
    path: str | Path, task: str | None = None, threads: int | None = None, test_crops: int = 1
) -> Policy:
    """A trained policy folder, through ``policy.runtime`` (torch is imported only here).

    ``threads``: torch's intra-op threads for inference (on two shared cores one thread was five
    times faster than two: see docs/benchmarks.md, Robot). ``test_crops``: the policy acts on the
    mean action of that many crops of each frame (``core.action.TEST_CROPS``).
    """
    from policy.runtime import load_policy  # lazily: the controller must start without torch

    _set_torch_threads(threads)
    return load_policy(path, task=task, test_crops=test_crops)


def load_ensemble(
    paths: list[str | Path], task: str | None = None, threads: int | None = None, test_crops: int = 1
) -> Policy:
    """Trained policy folders acting as one (``policy.ensemble``: their mean action each step)."""
    from policy.ensemble import load_ensemble as load  # lazily, as load_checkpoint

    _set_torch_threads(threads)
    return load(paths, task=task, test_crops=test_crops)
