"""The action heads every trained model shares (the paper's): translation, 6-D rotation, gripper.

Encoder features → FC 512 → FC 256 (the latent) → the 3-D translation; the latent concatenated with
that translation → FC 256 → the 6-D rotation (so the rotation can depend on where the tool goes);
the gripper has its own classifier on the encoder's features, giving a logit for g(t+1). With
``chunk = K > 1`` (:mod:`policy.chunk`) the latent and translation also give ``future``: the poses
2 … K steps ahead, ``(B, K − 1, 9)``.

Example::

    >>> import torch
    >>> out = ActionHeads(64)(torch.zeros(2, 64))
    >>> sorted(out), tuple(out["rotation"].shape)
    (['gripper_logit', 'rotation', 'translation'], (2, 6))
"""

from __future__ import annotations

import torch
from torch import nn

from policy.chunk import POSE_DIM, target_width


class ActionHeads(nn.Module):
    def __init__(self, in_features: int, hidden: int = 512, latent: int = 256, chunk: int = 1) -> None:
        super().__init__()
        target_width(chunk)  # refuses a chunk below 1
        self.chunk = chunk
        self.trunk = nn.Sequential(
            nn.Linear(in_features, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, latent), nn.ReLU(inplace=True)
        )
        self.translation = nn.Linear(latent, 3)
        self.rotation = nn.Sequential(nn.Linear(latent + 3, latent), nn.ReLU(inplace=True), nn.Linear(latent, 6))
        self.gripper = nn.Sequential(nn.Linear(in_features, latent), nn.ReLU(inplace=True), nn.Linear(latent, 1))
        # start the rotation at the identity's 6D [1,0,0,0,1,0]: demonstrations turn little per step
        nn.init.zeros_(self.rotation[-1].weight)
        with torch.no_grad():
            self.rotation[-1].bias.copy_(torch.tensor([1.0, 0, 0, 0, 1, 0]))
        if chunk > 1:  # the future poses, each starting at "here, unturned"
            self.future = nn.Sequential(
                nn.Linear(latent + 3, latent), nn.ReLU(inplace=True), nn.Linear(latent, POSE_DIM * (chunk - 1))
            )
            nn.init.zeros_(self.future[-1].weight)
            with torch.no_grad():
                self.future[-1].bias.copy_(torch.tensor([0.0, 0, 0, 1, 0, 0, 0, 1, 0]).repeat(chunk - 1))

    def forward(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        z = self.trunk(features)
        t = self.translation(z)
        zt = torch.cat([z, t], 1)
        out = {
            "translation": t,
            "rotation": self.rotation(zt),
            "gripper_logit": self.gripper(features).squeeze(1),
        }
        if self.chunk > 1:
            out["future"] = self.future(zt).view(-1, self.chunk - 1, POSE_DIM)
        return out
