"""The action heads every trained model shares (the paper's): translation, 6-D rotation, gripper.

Encoder features → FC 512 → FC 256 (the latent) → the 3-D translation; the latent concatenated with
that translation → FC 256 → the 6-D rotation (so the rotation can depend on where the tool goes);
the gripper has its own classifier on the encoder's features, giving a logit for g(t+1). With
``chunk = K > 1`` (:mod:`policy.chunk`) the latent and translation also give ``future``: the poses
2 … K steps ahead, ``(B, K − 1, 9)``.

With ``mixture = M > 1`` the translation is a mixture of M Gaussians (robomimic's BC-GMM, Mandlekar
et al. 2021): ``mixture_logits (B, M)``, ``mixture_means (B, M, 3)`` and ``mixture_scales (B, M, 3)``
(diagonal standard deviations, softplus + ``MIN_SCALE``), trained on their negative log-likelihood
(:func:`policy.loss.mixture_nll`). Where the demonstrations go two ways from one view — push on, or
lift away because the object is home — a regression head learns their mean, a step half up and half
on; the mixture keeps both. ``translation`` is then the mean of the most probable component (the
mode, deterministic as the controller needs), and the rotation and future poses read it detached.

Example::

    >>> import torch
    >>> out = ActionHeads(64)(torch.zeros(2, 64))
    >>> sorted(out), tuple(out["rotation"].shape)
    (['gripper_logit', 'rotation', 'translation'], (2, 6))
"""

from __future__ import annotations

import torch
from torch import nn

from core.training import MAX_MIXTURE
from policy.chunk import POSE_DIM, target_width

MIN_SCALE = 1e-3  # the mixture's least standard deviation (normalised translation units)


class ActionHeads(nn.Module):
    def __init__(
        self, in_features: int, hidden: int = 512, latent: int = 256, chunk: int = 1, mixture: int = 1
    ) -> None:
        super().__init__()
        target_width(chunk)  # refuses a chunk below 1
        if not isinstance(mixture, int) or isinstance(mixture, bool) or not 1 <= mixture <= MAX_MIXTURE:
            raise ValueError(
                f"mixture {mixture!r}: use a whole number, 1 (a regression head) to {MAX_MIXTURE} Gaussians"
            )
        self.chunk, self.mixture = chunk, mixture
        self.trunk = nn.Sequential(
            nn.Linear(in_features, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, latent), nn.ReLU(inplace=True)
        )
        # one component: the translation itself; M: M logits, M means and M scales
        self.translation = nn.Linear(latent, 3 if self.mixture == 1 else 7 * self.mixture)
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
        out, t = self._translation(self.translation(z))
        zt = torch.cat([z, t if self.mixture == 1 else t.detach()], 1)
        out |= {
            "translation": t,
            "rotation": self.rotation(zt),
            "gripper_logit": self.gripper(features).squeeze(1),
        }
        if self.chunk > 1:
            out["future"] = self.future(zt).view(-1, self.chunk - 1, POSE_DIM)
        return out

    def _translation(self, raw: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The translation head's output read as the translation, or as the mixture and its mode."""
        if self.mixture == 1:
            return {}, raw
        m = self.mixture
        logits, means, scales = raw[:, :m], raw[:, m : 4 * m].view(-1, m, 3), raw[:, 4 * m :].view(-1, m, 3)
        mixture = {
            "mixture_logits": logits,
            "mixture_means": means,
            "mixture_scales": nn.functional.softplus(scales) + MIN_SCALE,
        }
        mode = means[torch.arange(len(raw)), logits.argmax(1)]
        return mixture, mode
