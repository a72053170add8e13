"""A policy may see the frames of its last steps (``preprocess.history``): training stacks them, the
augmentations treat them alike, and the robot's step-by-step calls see what training saw."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.action import GRIPPER, Action
from core.geometry import rot_z
from policy.augment import Augment
from policy.dataset import SnapshotSteps
from policy.metrics import predict_episode
from policy.models import ModelError
from policy.preprocess import Preprocess, from_config
from policy.runtime import load_policy
from policy.snapshot import EpisodeData, load_snapshot, write_snapshot
from policy.synthetic import frame_for
from policy.train import TrainConfig, train


def vec(dx, gripper=0) -> np.ndarray:
    return Action(dx=np.asarray(dx, float), dR=rot_z(0.0), gripper=gripper).to_vector().astype(np.float32)


def episode(frames: np.ndarray, actions: np.ndarray, i: int = 0, split: str = "train") -> EpisodeData:
    return EpisodeData(
        id=f"ep{i:03d}",
        frames=frames,
        actions=actions,
        split=split,
        scene=f"room{i}",
        objects=["object0"],
        demo_id=i,
        scale=1.0,
        metric_scale_m=0.02,
        labels={"source": "synthetic"},
    )


def test_each_step_comes_with_the_frames_before_it(tmp_path):
    rng = np.random.default_rng(0)
    frames = np.stack([frame_for(60 + 30 * i, 100, rng) for i in range(4)])
    actions = np.stack([vec([0.3, 0, 0.5]), vec([0, 0, 0]), vec([0, 0.2, 0.4], 1), vec([0.2, 0, 0.3], 1)])
    write_snapshot(tmp_path / "snap", [episode(frames, actions)], {"task": "push"})
    episodes = load_snapshot(tmp_path / "snap").select("train")
    pre = Preprocess(history=2)
    steps = SnapshotSteps(episodes, pre, min_step_norm=0.05)  # step 1 is idle: left out, but still a past
    assert steps.index[:, 1].tolist() == [0, 2, 3]
    batch, _ = steps.batch([0, 1, 2])
    assert tuple(batch.shape) == (3, 6, 240, 240)
    small = [pre.small(episodes[0].frame(t)) for t in range(4)]
    for row, (past, now) in enumerate([(0, 0), (1, 2), (2, 3)]):  # the first step's past is itself
        np.testing.assert_array_equal(batch[row, :3].permute(1, 2, 0).numpy(), small[past])
        np.testing.assert_array_equal(batch[row, 3:].permute(1, 2, 0).numpy(), small[now])

    three = Preprocess(history=3).stack(torch.arange(4.0).view(4, 1, 1, 1).expand(4, 3, 1, 1))
    assert three[:, ::3, 0, 0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3]]
    with pytest.raises(ValueError, match="history 5"):
        Preprocess(history=5)
    assert "history" not in Preprocess().to_config() and from_config(pre.to_config()) == pre
    # the preprocessing decides what the network sees: a model parameter that disagrees is refused
    with pytest.raises(ModelError, match="set preprocess history"):
        TrainConfig(model="spatial", model_params={"history": 2}).checked()
    both = TrainConfig(model="spatial", model_params={"history": 2}, preprocess={"history": 2}).checked()
    assert both.model_params["history"] == 2 and both.checked() == both


def test_the_augmentations_draw_once_per_sample_for_all_its_frames():
    """Augmenting stacked frames [A, B] gives exactly [aug(A), aug(B)] with the same draws: the same
    crop, angle, mirror, jitter factors and cutout box on both."""
    g = torch.Generator().manual_seed(3)
    a, b = torch.rand(6, 3, 72, 72, generator=g), torch.rand(6, 3, 72, 72, generator=g)
    actions = torch.from_numpy(np.stack([vec([0.3, -0.2, 0.5], i % 2) for i in range(6)]))
    aug = Augment(["crop", "jitter", "rotate", "cutout", "flip"], crop=64)
    both, both_actions = aug(torch.cat([a, b], 1), actions, torch.Generator().manual_seed(7))
    alone_a, actions_a = aug(a, actions, torch.Generator().manual_seed(7))
    alone_b, _ = aug(b, actions, torch.Generator().manual_seed(7))
    torch.testing.assert_close(both[:, :3], alone_a)
    torch.testing.assert_close(both[:, 3:], alone_b)
    torch.testing.assert_close(both_actions, actions_a)
    assert not torch.equal(alone_a[0], alone_a[1])  # and the draws still differ between samples


def test_the_robot_step_by_step_sees_what_the_offline_metrics_see(synthetic_snapshot, tmp_path):
    snap = synthetic_snapshot(2, 6, ("train", "test"))
    cfg = TrainConfig(
        model="spatial",
        model_params={"width": 8, "keypoints": 4},
        preprocess={"size": 40, "crop": 32, "history": 2},
        augmentations=["crop"],
        steps=2,
        batch_size=4,
        checkpoint_every=10,
        eval_every=10,
        device="cpu",
    )
    policy = load_policy(train(cfg, snap, tmp_path / "run"), task="push")
    assert policy.config["history"] == 2 and policy.config["model_params"]["history"] == 2
    assert policy.model.encoder[0][0].in_channels == 6
    ep = load_snapshot(snap).select("test")[0]
    frames = [ep.frame(t) for t in range(ep.steps)]
    offline = policy.predict_batch(frames)
    policy.reset()
    online = np.stack([policy.predict(f) for f in frames])
    np.testing.assert_allclose(online, offline, atol=1e-5)
    np.testing.assert_allclose(predict_episode(policy, ep, batch_size=4), offline, atol=1e-5)  # batches overlap
    # without reset, the next episode's first step would see the last one's frame as its past
    carried = policy.predict(frames[0])
    policy.reset()
    assert not np.allclose(carried, policy.predict(frames[0]), atol=1e-6)
    np.testing.assert_allclose(policy.predict_batch(frames[:1])[0], offline[0], atol=1e-5)


def test_two_frames_learn_what_one_frame_cannot_show(tmp_path):
    """Whether the square moved right since the last step decides the gripper: invisible in one frame,
    plain in two. The square stands at one of four places, so the same frame comes with either label
    and no one-frame policy can beat the best guess per place; the net that sees the step before can."""
    rng = np.random.default_rng(1)
    places = np.array([70.0, 110.0, 150.0, 190.0])
    episodes, by_place = [], {}
    for i in range(4):
        u = places[rng.integers(0, 4, 13)]
        moved_right = np.concatenate([[False], np.diff(u) > 0])
        for x, m in zip(u[1:], moved_right[1:], strict=True):
            by_place.setdefault(x, []).append(m)
        frames = np.stack([frame_for(x, 120) for x in u])
        acts = np.stack([vec([0.3, 0, 0.5], int(m)) for m in moved_right])
        episodes.append(episode(frames, acts, i))
    write_snapshot(tmp_path / "snap", episodes, {"task": "push"})
    snap = load_snapshot(tmp_path / "snap")

    def accuracy(history: int) -> float:
        cfg = TrainConfig(
            model="spatial",
            model_params={"width": 8, "keypoints": 8},
            preprocess={"size": 48, "crop": 48, "history": history},
            augmentations=[],
            steps=250,
            batch_size=16,
            lr=3e-3,
            checkpoint_every=1000,
            eval_every=1000,
            device="cpu",
        )
        policy = load_policy(train(cfg, snap, tmp_path / f"h{history}"))
        right = [
            (predict_episode(policy, ep)[1:, GRIPPER] > 0.5) == (ep.actions()[1:, GRIPPER] > 0.5)
            for ep in snap.select("train")
        ]
        return float(np.concatenate(right).mean())

    best_guess = sum(max(sum(m), len(m) - sum(m)) for m in by_place.values()) / sum(map(len, by_place.values()))
    one, two = accuracy(1), accuracy(2)
    assert best_guess < 0.85 and one <= best_guess + 1e-9, (best_guess, one, two)
    assert two >= 0.95, (best_guess, one, two)
