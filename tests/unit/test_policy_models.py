"""Each model overfits two tiny demos; checkpoints save → load identically and refuse bad folders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.checkpoint import CheckpointError, load_checkpoint
from policy.runtime import load_policy
from policy.snapshot import load_snapshot
from policy.train import TrainConfig, train

pytestmark = pytest.mark.usefixtures("torch_one_thread")

TINY = {"size": 72, "crop": 64}  # the paper's layers on 64×64 crops: same code, seconds on a CPU


@pytest.fixture(scope="module")
def snap(synthetic_snapshot):
    return load_snapshot(synthetic_snapshot(3, steps=8, splits=("train", "train", "val")))


def train_frames(snap):
    episodes = snap.select("train")
    return [e.frame(t) for e in episodes for t in range(e.steps)], np.concatenate([e.actions() for e in episodes])


@pytest.mark.parametrize(
    "model, params, steps, lr",
    [
        ("paper", {}, 100, 3e-4),
        ("resnet18", {"width": 16}, 80, 1e-3),
        ("spatial", {"width": 16}, 80, 1e-3),
        ("knn", {"k": 1}, 1, 1e-3),
    ],
)
def test_each_model_overfits_two_demos(snap, tmp_path, model, params, steps, lr):
    cfg = TrainConfig(
        model=model,
        model_params=params,
        augmentations=[],
        steps=steps,
        batch_size=16,
        lr=lr,
        preprocess=TINY,
        checkpoint_every=1000,
        eval_every=50,
    )
    losses = []
    out = train(cfg, snap, tmp_path / model, progress=lambda p: losses.append(p.loss))
    policy = load_policy(out, task="push")
    frames, actions = train_frames(snap)
    pred = policy.predict_batch(frames)
    mse = float(((pred[:, :9] - actions[:, :9]) ** 2).mean())
    spread = float(actions[:, :9].var(axis=0).mean())  # what predicting the mean would score
    assert mse < 0.05 * spread, (mse, spread)
    np.testing.assert_array_equal(pred[:, 9] > 0.5, actions[:, 9] > 0.5)
    if losses:
        assert losses[-1] < 0.2 * losses[0]
    curves = json.loads((out / "curves.json").read_text())
    assert len(curves["train"]) == max(steps, 1) and curves["val"]


def test_save_load_gives_identical_outputs(snap, tmp_path):
    cfg = TrainConfig(
        model="resnet18",
        model_params={"width": 8},
        augmentations=["crop", "flip"],
        steps=3,
        batch_size=4,
        preprocess=TINY,
    )
    out = train(cfg, snap, tmp_path / "r")
    frames, _ = train_frames(snap)
    a = load_policy(out).predict_batch(frames[:5])
    b = load_policy(out).predict_batch(frames[:5])
    np.testing.assert_array_equal(a, b)
    single = load_policy(out).predict(frames[0])
    assert single.shape == (10,) and single.dtype == np.float32
    np.testing.assert_allclose(single, a[0], atol=1e-6)
    # the output is in the core.action layout: an orthonormal 6D and a probability
    r1, r2 = a[:, 3:6], a[:, 6:9]
    np.testing.assert_allclose(np.linalg.norm(r1, axis=1), 1, atol=1e-5)
    np.testing.assert_allclose((r1 * r2).sum(1), 0, atol=1e-5)
    assert ((0 <= a[:, 9]) & (a[:, 9] <= 1)).all()
    config = load_policy(out).config
    assert config["snapshot_hash"] == snap.hash and config["task"] == "push"
    assert config["median_metric_step_m"] == pytest.approx(snap.normalisation["median_metric_step_m"])


@pytest.fixture(scope="module")
def checkpoint(snap, tmp_path_factory):
    cfg = TrainConfig(model="paper", augmentations=[], steps=1, batch_size=2, preprocess=TINY)
    return train(cfg, snap, tmp_path_factory.mktemp("ckpt") / "p")


def folder_bytes(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_checkpoint_of_another_task_or_layout_is_refused_and_left_alone(checkpoint, tmp_path):
    before = folder_bytes(checkpoint)
    with pytest.raises(CheckpointError, match="'push' policy, not 'stack'.*trained for 'stack'"):
        load_policy(checkpoint, task="stack")
    with pytest.raises(CheckpointError, match="laid out"):
        load_checkpoint(checkpoint, action_layout=("dx", "dy", "dz", "gripper"))
    assert folder_bytes(checkpoint) == before
    import shutil

    other = tmp_path / "other"
    shutil.copytree(checkpoint, other)
    config = json.loads((other / "config.json").read_text())
    config["action_layout"] = config["action_layout"][::-1]
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="retrain the policy"):
        load_policy(other)


@pytest.mark.parametrize("damage", ["truncate", "garble", "delete"])
def test_corrupt_weights_are_refused(checkpoint, tmp_path, damage):
    import shutil

    folder = tmp_path / "c"
    shutil.copytree(checkpoint, folder)
    weights = folder / "model.safetensors"
    data = weights.read_bytes()
    if damage == "truncate":
        weights.write_bytes(data[: len(data) // 2])
    elif damage == "garble":
        weights.write_bytes(b"\xff" * 64 + data[64:])
    else:
        weights.unlink()
    before = folder_bytes(folder)
    with pytest.raises(CheckpointError, match="retrain or restore"):
        load_policy(folder)
    assert folder_bytes(folder) == before
