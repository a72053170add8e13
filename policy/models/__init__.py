"""The policy models behind one interface: ``build_model(name, params)``.

Every model maps a normalised ``(B, 3h, crop, crop)`` batch (h = 1, or the steps of a policy's
``history``: :mod:`policy.preprocess`) to ``{"translation": (B, 3),
"rotation": (B, 6), "gripper_logit": (B,)}`` (and ``"future": (B, K − 1, 9)`` when built with
``chunk = K > 1``: :mod:`policy.chunk`; and the mixture's ``mixture_logits``, ``mixture_means``
and ``mixture_scales`` when built with ``mixture = M > 1``: :mod:`policy.models.heads`);
``trainable`` says whether gradient steps apply (the kNN baseline is fitted instead). ``params``
are the constructor's keyword arguments, saved in the checkpoint's config so the same model can be
rebuilt without pickle.

Example::

    >>> net = build_model("paper", {"input_size": 64})
    >>> net.trainable
    True
"""

from __future__ import annotations

from torch import nn

from policy.models.knn import KNNPolicy
from policy.models.paper import PaperNet
from policy.models.resnet import ResNetPolicy
from policy.models.spatial import SpatialPolicy

MODELS: dict[str, type[nn.Module]] = {
    "paper": PaperNet,
    "resnet18": ResNetPolicy,
    "spatial": SpatialPolicy,
    "knn": KNNPolicy,
}


class ModelError(ValueError):
    """An unknown model name or parameter."""


def build_model(name: str, params: dict | None = None) -> nn.Module:
    if name not in MODELS:
        raise ModelError(f"unknown model {name!r}: choose from {list(MODELS)}")
    try:
        model = MODELS[name](**(params or {}))
    except TypeError as exc:
        raise ModelError(f"model {name!r} does not take these parameters {params}: {exc}") from exc
    except ValueError as exc:  # a parameter the model takes, out of its range
        raise ModelError(f"model {name!r}: {exc}") from exc
    model.trainable = getattr(MODELS[name], "trainable", True)
    return model
