"""The behaviour-cloning loss: the paper's translation terms, a rotation term, the gripper's BCE.

``total = l1·L1(t) + l2·L2(t) + direction·∠(t̂, t) + rotation·MSE(r̂6, r6) + gripper·BCE(ĝ, g)
+ chunk·(L1 + L2 + MSE)(future)``

- L1 and L2 are means over the batch and the 3 normalised translation entries;
- the direction term is the mean angle (radians, ``arccos`` of the cosine) between predicted and
  recorded translation, over all three components: the authors kept x and z only (the plane of a
  level camera), but stacking lifts and lowers, and the vertical (y, down) component is exactly
  where a stack is won or lost; steps that barely move (recorded norm below ``min_norm``) carry no
  direction and are left out of that term;
- the rotation term is the mean squared error of the 6-D entries; its weight defaults to 1 (the
  authors' code defaulted it to 0, so their rotation head never learnt);
- the gripper term is the binary cross-entropy of the logit for g(t+1);
- with action chunks (:mod:`policy.chunk`: targets wider than the action, a ``future`` prediction),
  the chunk term is L1 + L2 of the future translations plus the MSE of their 6-D rotations;
- with a mixture head (``mixture_means`` in the prediction: :mod:`policy.models.heads`) the
  translation is learnt from the mixture's negative log-likelihood (:func:`mixture_nll`, weight
  ``mixture``) in place of L1, L2 and the direction, which are still reported, of its mode: a loss on
  the mode alone would pull every view's modes together again.

Example::

    >>> import torch
    >>> target = torch.tensor([[0.5, 0, 0.5, 1, 0, 0, 0, 1, 0, 1.0]])
    >>> pred = {"translation": target[:, :3], "rotation": target[:, 3:9], "gripper_logit": torch.tensor([9.0])}
    >>> total, parts = bc_loss(pred, target)
    >>> round(float(parts["l2"]), 6), round(float(parts["rotation"]), 6)
    (0.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F

from core.action import ACTION_DIM, GRIPPER, ROTATION_6D, TRANSLATION


@dataclass(frozen=True)
class LossWeights:
    l1: float = 1.0
    l2: float = 1.0
    direction: float = 0.1  # radians are on a larger scale than normalised translations
    rotation: float = 1.0
    gripper: float = 1.0
    chunk: float = 1.0  # the future poses of an action chunk (no effect without one)
    mixture: float = 1.0  # a mixture head's negative log-likelihood (no effect without one)
    min_norm: float = 1e-3  # recorded translations shorter than this have no direction

    def to_config(self) -> dict:
        return asdict(self)

    @classmethod
    def from_config(cls, config: dict | None) -> LossWeights:
        config = dict(config or {})
        unknown = set(config) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown loss weights {sorted(unknown)}: use {[f.name for f in fields(cls)]}")
        return cls(**config)


def direction_angle(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Per-row angle (radians) between two batches of 3-vectors."""
    cos = (pred * target).sum(-1) / (pred.norm(dim=-1) * target.norm(dim=-1) + eps)
    # arccos' slope is infinite at ±1: clamp so a perfect prediction has a finite (zero) gradient
    return torch.arccos(cos.clamp(-1 + 1e-6, 1 - 1e-6))


def mixture_nll(pred: dict[str, torch.Tensor], t: torch.Tensor) -> torch.Tensor:
    """Per-row negative log-likelihood of translations ``t (B, 3)`` under the predicted mixture of
    diagonal Gaussians (``mixture_logits``, ``mixture_means``, ``mixture_scales``).

    >>> one = {"mixture_logits": torch.zeros(1, 1), "mixture_means": torch.zeros(1, 1, 3),
    ...        "mixture_scales": torch.ones(1, 1, 3)}
    >>> round(float(mixture_nll(one, torch.zeros(1, 3))[0]), 4)  # 3/2 · log 2π
    2.7568
    """
    means, scales = pred["mixture_means"], pred["mixture_scales"]
    z = (t.unsqueeze(1) - means) / scales
    log_n = (-0.5 * z**2 - scales.log() - 0.5 * math.log(2 * math.pi)).sum(-1)  # (B, M)
    return -torch.logsumexp(F.log_softmax(pred["mixture_logits"], 1) + log_n, 1)


def bc_loss(
    pred: dict[str, torch.Tensor],
    target: torch.Tensor,
    weights: LossWeights = LossWeights(),
    moving: torch.Tensor | None = None,
):
    """``(total, parts)`` for predictions (see ``policy.models``) against actions ``(B, 10)`` (or
    chunk targets ``(B, 10 + 9·(K − 1))`` for a model that predicts ``future``). ``moving`` (B,)
    bool: only those rows teach the motion (translation, direction, rotation, chunk); every row
    teaches the gripper."""
    if ("future" in pred) != (target.shape[1] > ACTION_DIM):
        raise ValueError(
            f"targets of {target.shape[1]} columns for a model {'with' if 'future' in pred else 'without'} "
            "an action chunk: train with the model's chunk length"
        )
    g = target[:, GRIPPER]
    gripper = F.binary_cross_entropy_with_logits(pred["gripper_logit"], g)
    if moving is not None:  # the motion terms on the moving rows alone (none in the batch: zero)
        pred = {k: v[moving] for k, v in pred.items()}
        target = target[moving]
    t, r = target[:, TRANSLATION], target[:, ROTATION_6D]
    directed = t.norm(dim=-1) >= weights.min_norm
    angles = direction_angle(pred["translation"][directed], t[directed])

    def mean_of(loss, a, b):
        return loss(a, b) if len(a) else t.new_zeros(())

    parts = {
        "l1": mean_of(F.l1_loss, pred["translation"], t),
        "l2": mean_of(F.mse_loss, pred["translation"], t),
        "direction": angles.mean() if len(angles) else t.new_zeros(()),
        "rotation": mean_of(F.mse_loss, pred["rotation"], r),
        "gripper": gripper,
    }
    if "future" in pred:
        future = target[:, ACTION_DIM:].reshape(pred["future"].shape)
        ft, pt = future[..., :3], pred["future"][..., :3]
        parts["chunk"] = (
            mean_of(F.l1_loss, pt, ft)
            + mean_of(F.mse_loss, pt, ft)
            + mean_of(F.mse_loss, pred["future"][..., 3:], future[..., 3:])
        )
    unweighted = set()
    if "mixture_means" in pred:  # the mixture's likelihood teaches the translation; L1, L2, direction only reported
        parts["mixture"] = mixture_nll(pred, t).mean() if len(t) else t.new_zeros(())
        unweighted = {"l1", "l2", "direction"}
    total = sum(getattr(weights, name) * value for name, value in parts.items() if name not in unweighted)
    return total, parts
