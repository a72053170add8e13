"""A trained policy at run time: camera frame in, action vector out (the robot controller's contract).

``predict`` returns the core.action layout ``[dx, dy, dz, r11, r21, r31, r12, r22, r32, gripper]``:
the translation normalised as in training (the controller scales it by a step length in metres),
the rotation's 6D made orthonormal (Gram–Schmidt, as ``core.geometry.matrix_from_rot6d``), and
the **probability** that the gripper is closed at t+1. A policy trained with action chunks
(``chunk > 1``: :mod:`policy.chunk`) acts, in :meth:`LoadedPolicy.predict`, on the temporal ensemble
of its last ``chunk`` predictions; :meth:`LoadedPolicy.reset` forgets them (a new episode), and
``predict_batch`` gives each frame's own action (the offline metrics' view).

A policy with ``history = h > 1`` (:mod:`policy.preprocess`) sees each step's frame with the
``h − 1`` before it: :meth:`LoadedPolicy.predict` keeps them between calls (one call per control
step, as the controller makes; :meth:`LoadedPolicy.reset` forgets them), and ``predict_batch`` reads
its frames as one episode's consecutive steps.

Example::

    >>> policy = load_policy("runs/push-paper", task="push")   # doctest: +SKIP
    >>> policy.predict(frame_rgb).shape                          # doctest: +SKIP
    (10,)
    >>> policy.config["median_metric_step_m"]                    # doctest: +SKIP
    0.012
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Sequence

import numpy as np
import torch

from core.action import ACTION_DIM
from policy.checkpoint import load_checkpoint
from policy.chunk import TemporalEnsemble
from policy.preprocess import Preprocess, crop_offsets, from_config


def orthonormal_6d(r6: torch.Tensor) -> torch.Tensor:
    """Gram–Schmidt on the two columns of ``(B, 6)`` rotations; returns their 6D again."""
    a1, a2 = r6[:, 0:3], r6[:, 3:6]
    b1 = a1 / a1.norm(dim=1, keepdim=True).clamp_min(1e-8)
    a2 = a2 - (b1 * a2).sum(1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=1, keepdim=True).clamp_min(1e-8)
    return torch.cat([b1, b2], 1)


def combine_actions(actions: np.ndarray) -> np.ndarray:
    """``(K, B, 10)`` or ``(K, 10)`` actions (of K policies, or of one policy's K crops) → their
    combination ``(B, 10)`` or ``(10,)``: the mean translation, the mean of the 6D rotations made
    orthonormal again, the mean probability that the gripper is closed."""
    a = np.asarray(actions, dtype=np.float32)
    mean = a.mean(axis=0)
    flat = mean.reshape(-1, mean.shape[-1])
    flat[:, 3:9] = orthonormal_6d(torch.from_numpy(flat[:, 3:9].copy())).numpy()
    return flat.reshape(mean.shape)


def action_vectors(out: dict[str, torch.Tensor]) -> torch.Tensor:
    """Model outputs → ``(B, 10)`` action vectors with the gripper as a probability."""
    return torch.cat(
        [out["translation"], orthonormal_6d(out["rotation"]), torch.sigmoid(out["gripper_logit"]).unsqueeze(1)], 1
    )


class LoadedPolicy:
    """A checkpoint ready to act; ``config`` summarises what the controller needs to know."""

    def __init__(
        self,
        model: torch.nn.Module,
        preprocess: Preprocess,
        config: dict,
        device: str = "cpu",
        ensemble_decay: float = 0.5,
        test_crops: int = 1,
    ) -> None:
        # channels-last lets oneDNN skip a layout conversion per convolution: ~15 % faster at batch 1 on the CPU
        self.model = model.to(device).eval().to(memory_format=torch.channels_last)
        self.preprocess = preprocess
        self.config = config
        self.device = device
        chunk = int(config.get("chunk", 1))
        self.ensemble = TemporalEnsemble(chunk, ensemble_decay) if chunk > 1 else None
        self.history = preprocess.history
        self._past: deque[torch.Tensor] = deque(maxlen=self.history - 1)  # earlier steps' inputs, oldest first
        # test-time crops: each step's action is the mean of the actions for these crops of its frame
        self.offsets = crop_offsets(preprocess.size - preprocess.crop, test_crops)
        self.config = {**config, "test_crops": test_crops}

    @torch.inference_mode()
    def _outputs(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model(x.to(self.device).contiguous(memory_format=torch.channels_last))

    def outputs(self, images: np.ndarray | Sequence[np.ndarray]) -> dict[str, torch.Tensor]:
        """The model's raw heads for RGB uint8 frames (with history: one episode's consecutive steps,
        the first with no past)."""
        return self._outputs(self.preprocess.stack(self.preprocess(images)))

    def predict_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """RGB uint8 frames (any size, each squashed as the pipeline does) → ``(B, 10)`` float32; with
        history, the frames are one episode's consecutive steps, the first with no past. With test
        crops, each frame's action is the combination of its crops' (as :meth:`predict`)."""
        if len(self.offsets) == 1:
            return action_vectors(self.outputs(images)).float().cpu().numpy()
        k = len(self.offsets)
        crops = self.preprocess(images, self.offsets)  # each frame squashed once, its crops in a row
        crops = crops.view(-1, k, *crops.shape[1:])
        # each crop position through the net as one batch, with its history stacked: (k · B, …)
        x = torch.cat([self.preprocess.stack(crops[:, j]) for j in range(k)])
        actions = action_vectors(self._outputs(x)).float().cpu().numpy()
        return combine_actions(actions.reshape(k, -1, actions.shape[-1]))

    def predict(self, image_rgb_uint8: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame ``(H, W, 3)`` → the action ``(10,)`` float32 (the ensemble's, with chunks)."""
        image = np.asarray(image_rgb_uint8)
        if image.ndim != 3:
            raise ValueError(f"predict takes one frame (H, W, 3), got shape {image.shape}: use predict_batch")
        x = self.preprocess([image], self.offsets)  # (crops, 3, crop, crop)
        if self.history > 1:
            past = list(self._past) or [x]  # an episode's first step: its own frame stands in for the past
            stacked = torch.cat([past[0]] * (self.history - 1 - len(past)) + past + [x], 1)
            self._past.append(x)
            x = stacked
        out = self._outputs(x)
        action = combine_actions(action_vectors(out).float().cpu().numpy())
        if self.ensemble is None:
            return action
        return self.ensemble(action, out["future"].float().mean(0).cpu().numpy())

    def reset(self) -> None:
        """A new episode: earlier frames and predictions no longer apply."""
        self._past.clear()
        if self.ensemble is not None:
            self.ensemble.reset()


def load_policy(
    path: str | os.PathLike, task: str | None = None, device: str = "cpu", test_crops: int = 1
) -> LoadedPolicy:
    """Load a checkpoint folder (refusing another task or action layout) for inference; with
    ``test_crops`` (``core.action.TEST_CROPS``) it acts on the mean action of that many crops."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    ckpt = load_checkpoint(path, task=task)
    cfg, norm = ckpt.config, ckpt.normalisation
    pre = from_config(cfg.get("preprocess"))
    snapshot = cfg.get("snapshot", {})
    summary = {
        "task": cfg.get("task"),
        "action_layout": list(cfg["action_layout"]),
        "action_dim": ACTION_DIM,
        "model": cfg["model"],
        "model_params": cfg.get("model_params", {}),
        "chunk": int(cfg.get("model_params", {}).get("chunk", 1)),
        "preprocess": cfg.get("preprocess") or pre.to_config(),
        "history": pre.history,
        "augmentations": cfg.get("augmentations", []),
        "median_step_norm": norm.get("median_step_norm"),
        "median_metric_step_m": norm.get("median_metric_step_m"),
        "snapshot_id": snapshot.get("id"),
        "snapshot_hash": snapshot.get("hash"),
        "code_version": cfg.get("code_version"),
        "steps": cfg.get("training", {}).get("steps"),
        "path": str(ckpt.folder),
    }
    return LoadedPolicy(ckpt.model, pre, summary, device=device, test_crops=test_crops)
