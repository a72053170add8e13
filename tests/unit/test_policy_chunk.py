"""Action chunks: future poses composed exactly, mirrored like the action, learnt by a model, and
ensembled at run time."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.action import Action, flip_vectors
from core.geometry import relative_motion, rot6d_from_matrix, rot_z
from core.training import TrainingParamsError, check_train_params
from policy.augment import Augment, flip_actions
from policy.chunk import ChunkError, TemporalEnsemble, chunk_targets, future_poses, target_width
from policy.dataset import SnapshotSteps
from policy.loss import bc_loss
from policy.models import ModelError
from policy.runtime import load_policy
from policy.snapshot import load_snapshot
from policy.train import TrainConfig, train

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def random_trajectory(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    Rs, cs = [np.eye(3)], [np.zeros(3)]
    for _ in range(n - 1):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, 0.2)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        step = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        Rs.append(Rs[-1] @ step)
        cs.append(cs[-1] + rng.normal(scale=0.1, size=3))
    return Rs, cs


def actions_of(Rs, cs) -> np.ndarray:
    rows = []
    for t in range(len(Rs) - 1):
        dx, dR = relative_motion(Rs[t], cs[t], Rs[t + 1], cs[t + 1])
        rows.append(Action(dx=dx, dR=dR, gripper=t % 2).to_vector())
    return np.stack(rows)


def test_future_poses_are_the_trajectory_seen_from_each_frame_and_hold_at_the_end():
    Rs, cs = random_trajectory(9)
    actions = actions_of(Rs, cs)  # 8 steps: pose t+1 of frame t
    future = future_poses(actions, 4)
    assert future.shape == (8, 3, 9)
    for t in range(8):
        for i in range(3):
            k = min(t + 2 + i, 8)  # the pose 2 + i steps ahead, or the last one
            dx, dR = relative_motion(Rs[t], cs[t], Rs[k], cs[k])
            np.testing.assert_allclose(future[t, i, :3], dx, atol=1e-5)
            np.testing.assert_allclose(future[t, i, 3:], rot6d_from_matrix(dR), atol=1e-5)
    targets = chunk_targets(actions, 4)
    assert targets.shape == (8, target_width(4)) == (8, 37)
    np.testing.assert_allclose(targets[:, :10], actions, atol=1e-6)


def test_a_mirrored_chunk_is_the_chunk_of_the_mirrored_actions():
    Rs, cs = random_trajectory(7, seed=3)
    actions = actions_of(Rs, cs)
    mirrored_then_chunked = chunk_targets(flip_vectors(actions), 3)
    chunked_then_mirrored = flip_actions(torch.from_numpy(chunk_targets(actions, 3))).numpy()
    np.testing.assert_allclose(chunked_then_mirrored, mirrored_then_chunked, atol=1e-5)
    # and the augmentation mirrors the whole row per sample
    images = torch.rand(64, 3, 72, 72)
    target = torch.from_numpy(chunk_targets(actions, 3)[[0]]).repeat(64, 1)
    _, out = Augment(["flip"], crop=64)(images, target, torch.Generator().manual_seed(0))
    flipped = (out[:, 0] != target[:, 0]).numpy()
    assert 0 < flipped.sum() < 64
    np.testing.assert_allclose(out[flipped], flip_actions(target[flipped]), atol=0)
    np.testing.assert_allclose(out[~flipped], target[~flipped], atol=0)


def test_the_ensemble_of_consistent_predictions_is_the_step_and_an_outlier_is_outvoted():
    Rs, cs = random_trajectory(12, seed=5)
    actions = actions_of(Rs, cs)
    targets = chunk_targets(actions, 4)
    ens = TemporalEnsemble(4, decay=0.5)
    for t in range(6):  # every prediction is the truth: each step's ensemble is that step
        out = ens(targets[t, :10], targets[t, 10:].reshape(3, 9))
        np.testing.assert_allclose(out, actions[t], atol=1e-5)
    assert len(ens.history) == 4
    wrong = actions[6].copy()
    wrong[:3] += np.array([1.0, 0, 0])
    out = ens(wrong, targets[6, 10:].reshape(3, 9))
    share = (out[0] - actions[6, 0]) / 1.0  # the newest's weight among 1, e^-0.5, e^-1, e^-1.5
    assert share == pytest.approx(1 / sum(np.exp(-0.5 * j) for j in range(4)), abs=1e-4)
    ens.reset()
    np.testing.assert_allclose(ens(wrong, targets[6, 10:].reshape(3, 9)), wrong, atol=1e-6)


def test_bad_chunks_are_refused():
    with pytest.raises(ChunkError):
        target_width(0)
    with pytest.raises(ValueError, match="chunk"):
        TrainConfig(chunk=0).checked()
    with pytest.raises(ModelError, match="no action chunk"):
        TrainConfig(model="knn", chunk=3).checked()
    for bad in ({"chunk": 0}, {"chunk": 2.5}, {"min_step_norm": 1.5}):
        with pytest.raises(TrainingParamsError):
            check_train_params({"dataset_id": 1, **bad})
    assert check_train_params({"dataset_id": 1, "chunk": 10, "min_step_norm": 0.05})["chunk"] == 10
    pred = {"translation": torch.zeros(2, 3), "rotation": torch.zeros(2, 6), "gripper_logit": torch.zeros(2)}
    with pytest.raises(ValueError, match="chunk length"):
        bc_loss(pred, torch.zeros(2, target_width(3)))


def test_a_chunked_policy_learns_its_futures_and_acts_on_their_ensemble(synthetic_snapshot, tmp_path):
    snap = load_snapshot(synthetic_snapshot(3, steps=8, splits=("train", "train", "val")))
    cfg = TrainConfig(
        model="spatial",
        model_params={"width": 16},
        augmentations=[],
        # 300 steps left the futures' error at 11 % of their spread on one machine (the bar is
        # 10 %); 500 steps leave 0.9–3.0 % over three seeds
        steps=500,
        batch_size=16,
        lr=1e-3,
        chunk=3,
        preprocess={"size": 72, "crop": 64},
        checkpoint_every=1000,
        eval_every=50,
    )
    out = train(cfg, snap, tmp_path / "chunk")
    policy = load_policy(out, task="push")
    assert policy.config["chunk"] == 3
    steps = SnapshotSteps(snap.select("train"), policy.preprocess, chunk=3)
    assert steps.actions.shape[1] == target_width(3)
    episode = snap.select("train")[0]
    frames = [episode.frame(t) for t in range(episode.steps)]
    outputs = policy.outputs(frames)
    future = outputs["future"].numpy().reshape(len(frames), -1)
    truth = chunk_targets(episode.actions(), 3)[:, 10:]
    spread = float(truth.var(axis=0).mean())
    assert float(((future - truth) ** 2).mean()) < 0.1 * spread
    # the first step of an episode acts on its own prediction; later ones on the ensemble
    policy.reset()
    first = policy.predict(frames[0])
    np.testing.assert_allclose(first, policy.predict_batch(frames[:1])[0], atol=1e-5)
    second = policy.predict(frames[1])
    alone = policy.predict_batch(frames[1:2])[0]
    assert not np.allclose(second[:3], alone[:3], atol=1e-7)
    policy.reset()
    np.testing.assert_allclose(policy.predict(frames[1]), alone, atol=1e-5)


def test_rotation_targets_turn_with_the_chunk():
    step = Action(dx=np.array([0.1, 0, 0]), dR=rot_z(np.radians(10))).to_vector()
    future = future_poses(np.stack([step] * 3), 3)[0]
    # two steps of (0.1 along x, then turn 10°): x, then the turned x
    np.testing.assert_allclose(
        future[0, :3], [0.1 + 0.1 * np.cos(np.radians(10)), 0.1 * np.sin(np.radians(10)), 0], atol=1e-6
    )
    np.testing.assert_allclose(future[0, 3:], rot6d_from_matrix(rot_z(np.radians(20))), atol=1e-6)
