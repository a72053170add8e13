"""Nearest neighbours over frozen features (VINN-style, Pari et al. 2021), the cheap baseline.

A frame's features are its normalised input average-pooled to ``pool × pool`` (no pretrained
encoder can be fetched here, and these need no training); the bank holds the features and actions
of every training frame. A prediction averages the actions of the ``k`` nearest frames, weighted by
``softmax(−distance / temperature)`` with distances as root-mean-square differences per feature
(so the temperature does not depend on the feature size); the gripper's average is a probability.

Example::

    >>> import torch
    >>> knn = KNNPolicy(bank_size=0)
    >>> feats = knn.features(torch.zeros(2, 3, 64, 64))
    >>> knn.fit(feats, torch.zeros(2, 10)); knn.bank_size
    2
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from core.action import GRIPPER, ROTATION_6D, TRANSLATION


class KNNPolicy(nn.Module):
    trainable = False

    def __init__(
        self,
        bank_size: int = 0,
        pool: int = 16,
        k: int = 5,
        temperature: float = 0.05,
        input_size: int = 224,
        history: int = 1,
    ) -> None:
        super().__init__()  # history: the steps whose frames come stacked in, each pooled alike
        self.pool, self.k, self.temperature = pool, k, temperature
        self.register_buffer("bank_features", torch.zeros(bank_size, 3 * history * pool * pool))
        self.register_buffer("bank_actions", torch.zeros(bank_size, 10))

    @property
    def bank_size(self) -> int:
        return int(self.bank_features.shape[0])

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return F.adaptive_avg_pool2d(x, self.pool).flatten(1)

    def fit(self, features: torch.Tensor, actions: torch.Tensor) -> None:
        """Replace the bank with these training frames' features and actions."""
        self.bank_features = features.detach().float().clone()
        self.bank_actions = actions.detach().float().clone()

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        if self.bank_size == 0:
            raise RuntimeError("the kNN bank is empty: fit it on training frames first (policy.train)")
        f = self.features(x)
        d = torch.cdist(f, self.bank_features) / f.shape[1] ** 0.5
        k = min(self.k, self.bank_size)
        dist, idx = d.topk(k, dim=1, largest=False)
        w = torch.softmax(-dist / self.temperature, dim=1).unsqueeze(-1)
        a = (self.bank_actions[idx] * w).sum(1)
        p = a[:, GRIPPER].clamp(1e-4, 1 - 1e-4)
        return {"translation": a[:, TRANSLATION], "rotation": a[:, ROTATION_6D], "gripper_logit": torch.logit(p)}
