"""Mixture heads: the translation as a mixture of Gaussians keeps two ways a view is left by, where
a regression head learns their mean; trained, saved and acted on through the same interfaces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.training import TrainingParamsError, check_train_params
from policy.loss import bc_loss, mixture_nll
from policy.models import ModelError, build_model
from policy.models.heads import ActionHeads
from policy.runtime import load_policy
from policy.snapshot import load_snapshot
from policy.train import TrainConfig, train

pytestmark = pytest.mark.usefixtures("torch_one_thread")

WAY = torch.tensor([0.4, -0.3, 0.5])  # push on; its opposite: back away (normalised translations)


def _two_ways(mixture: int, steps: int = 400) -> torch.Tensor:
    """The translation a head learns from one view left half the time by ``WAY``, half by ``−WAY``."""
    torch.manual_seed(0)
    heads = ActionHeads(8, hidden=32, latent=16, mixture=mixture)
    opt = torch.optim.Adam(heads.parameters(), lr=3e-3)
    features = torch.ones(64, 8)  # one view: nothing tells the two ways apart
    sign = torch.tensor([1.0, -1.0]).repeat(32).unsqueeze(1)
    target = torch.cat([sign * WAY, torch.tensor([1.0, 0, 0, 0, 1, 0, 0]).expand(64, 7)], 1)
    for _ in range(steps):
        total, _ = bc_loss(heads(features), target)
        opt.zero_grad()
        total.backward()
        opt.step()
    with torch.no_grad():
        return heads(features[:1])["translation"][0]


def test_a_mixture_keeps_both_ways_where_a_regression_head_goes_half_way():
    regression, mode = _two_ways(1), _two_ways(2)
    assert float(regression.norm()) < 0.1 * float(WAY.norm())  # the mean of the two: nearly still
    assert min(float((mode - WAY).norm()), float((mode + WAY).norm())) < 0.1 * float(WAY.norm())


def test_the_mixture_likelihood_teaches_the_translation_and_the_mode_is_reported():
    pred = {
        "translation": torch.tensor([[0.5, 0.0, 0.0]]),
        "rotation": torch.tensor([[1.0, 0, 0, 0, 1, 0]]),
        "gripper_logit": torch.tensor([0.0]),
        "mixture_logits": torch.tensor([[2.0, 0.0]]),
        "mixture_means": torch.tensor([[[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]]),
        "mixture_scales": torch.full((1, 2, 3), 0.1),
    }
    target = torch.tensor([[-0.5, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 1.0]])
    total, parts = bc_loss(pred, target)
    # L1 and L2 of the mode are reported, not added: the total is the likelihood's and the rest
    assert float(parts["l2"]) == pytest.approx(1.0 / 3)
    assert float(total) == pytest.approx(float(parts["mixture"] + parts["rotation"] + parts["gripper"]))
    # the target sits on the less likely component: its NLL is that component's share and density
    less = torch.log_softmax(torch.tensor([2.0, 0.0]), 0)[1]
    density = 3 * (-np.log(0.1) - 0.5 * np.log(2 * np.pi))
    assert float(parts["mixture"]) == pytest.approx(-float(less) - density, rel=1e-4)
    assert float(mixture_nll(pred, target[:, :3])[0]) == pytest.approx(float(parts["mixture"]))


def test_a_mixture_policy_trains_saves_and_acts_on_its_mode(synthetic_snapshot, tmp_path):
    snap = load_snapshot(synthetic_snapshot(2, steps=6, splits=("train", "val")))
    cfg = TrainConfig(
        model="spatial",
        model_params={"width": 8, "mixture": 3},
        augmentations=[],
        steps=20,
        batch_size=8,
        lr=1e-3,
        preprocess={"size": 72, "crop": 64},
        checkpoint_every=1000,
        eval_every=10,
    )
    policy = load_policy(train(cfg, snap, tmp_path / "mixture"), task="push")
    assert policy.config["model_params"]["mixture"] == 3
    episode = snap.select("train")[0]
    frames = [episode.frame(t) for t in range(episode.steps)]
    out = policy.outputs(frames)
    assert tuple(out["mixture_means"].shape) == (len(frames), 3, 3)
    assert bool((out["mixture_scales"] > 0).all())
    mode = out["mixture_means"][torch.arange(len(frames)), out["mixture_logits"].argmax(1)]
    np.testing.assert_allclose(out["translation"].numpy(), mode.numpy())
    actions = policy.predict_batch(frames)
    policy.reset()
    np.testing.assert_allclose(policy.predict(frames[0]), actions[0], atol=1e-5)


def test_bad_mixtures_are_refused():
    assert "mixture_means" not in build_model("spatial", {"width": 8, "mixture": 1})(torch.zeros(1, 3, 64, 64))
    for bad in (0, 17, 2.5):
        with pytest.raises(ModelError, match="mixture"):
            build_model("spatial", {"width": 8, "mixture": bad})
    with pytest.raises(ModelError, match="parameters"):
        build_model("knn", {"mixture": 3})
    for bad in ({"mixture": 0}, {"mixture": 2.5}, {"mixture": True}, {"mixture": 17}, "wide"):
        with pytest.raises(TrainingParamsError, match="model_params"):
            check_train_params({"dataset_id": 1, "model": "spatial", "model_params": bad})
    with pytest.raises(TrainingParamsError, match="knn"):
        check_train_params({"dataset_id": 1, "model": "knn", "model_params": {"mixture": 3}})
    ok = check_train_params({"dataset_id": 1, "model": "spatial", "model_params": {"width": 32, "mixture": 5}})
    assert ok["model_params"] == {"width": 32, "mixture": 5}
