"""Training: a run killed with SIGKILL resumes from its checkpoint and ends where an uninterrupted
run does; cancelling saves a resumable state; a finished run is not repeated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from policy.checkpoint import CheckpointError
from policy.resume import latest_step
from policy.snapshot import load_snapshot
from policy.train import TrainConfig, TrainingCancelled, train

pytestmark = pytest.mark.usefixtures("torch_one_thread")  # as the child: the same kernels, the same numbers
ROOT = Path(__file__).resolve().parents[2]
CONFIG = TrainConfig(
    model="paper",
    augmentations=["crop", "flip", "jitter", "cutout", "rotate"],
    steps=12,
    batch_size=4,
    lr=3e-4,
    preprocess={"size": 72, "crop": 64},
    checkpoint_every=3,
    eval_every=4,
)

# the child trains slowly (a pause per step) so that the parent can kill it mid-run
CHILD = """
import json, sys, time, torch
torch.set_num_threads(1)
from policy.train import TrainConfig, train
cfg = TrainConfig(**json.loads(sys.argv[1]))
train(cfg, sys.argv[2], sys.argv[3], progress=lambda p: time.sleep(0.4))
"""


@pytest.fixture(scope="module")
def snap_dir(synthetic_snapshot):
    return synthetic_snapshot(3, steps=6, splits=("train", "train", "val"), task="stack")


def weights(folder: Path) -> dict[str, torch.Tensor]:
    return load_file(folder / "model.safetensors")


def test_a_killed_run_resumes_from_its_checkpoint_and_matches_an_uninterrupted_one(snap_dir, tmp_path):
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps(asdict(CONFIG)), str(snap_dir), str(out)], env=env, cwd=ROOT
    )
    deadline = time.monotonic() + 120
    while latest_step(out) is None and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    child.send_signal(signal.SIGKILL)
    child.wait()
    killed_at = latest_step(out)
    assert killed_at is not None and killed_at < CONFIG.steps, "the child must die after a checkpoint, mid-run"
    assert not (out / "config.json").exists()  # no finished checkpoint yet

    seen = []
    train(CONFIG, snap_dir, out, progress=lambda p: seen.append(p.step), resume=True)
    assert seen[0] == killed_at + 1 and seen[-1] == CONFIG.steps  # continued, not from zero
    curves = json.loads((out / "curves.json").read_text())
    assert [s for s, _ in curves["train"]] == list(range(1, CONFIG.steps + 1))
    assert [s for s, _ in curves["val"]] == [4, 8, 12]
    assert json.loads((out / "config.json").read_text())["training"]["steps"] == CONFIG.steps

    straight = train(CONFIG, snap_dir, tmp_path / "straight")
    resumed, reference = weights(out), weights(straight)
    assert resumed.keys() == reference.keys()
    for name in reference:
        torch.testing.assert_close(resumed[name], reference[name], rtol=0, atol=1e-6)


def test_cancel_saves_a_state_that_resumes(snap_dir, tmp_path):
    out = tmp_path / "cancelled"
    with pytest.raises(TrainingCancelled, match="step 5"):
        train(CONFIG, snap_dir, out, progress=lambda p: p.step < 5)
    assert latest_step(out) == 5 and not (out / "config.json").exists()

    def boom(p):
        if p.step == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(CONFIG, snap_dir, out, progress=boom)
    assert latest_step(out) == 7
    seen = []
    train(CONFIG, snap_dir, out, progress=lambda p: seen.append(p.step))
    assert seen == list(range(8, 13))
    # a finished run started again (a redelivered job) does nothing
    again = []
    train(CONFIG, snap_dir, out, progress=lambda p: again.append(p.step))
    assert again == []


def test_resuming_with_another_configuration_is_refused(snap_dir, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(TrainingCancelled):
        train(CONFIG, snap_dir, out, progress=lambda p: p.step < 2)
    other = TrainConfig(**{**asdict(CONFIG), "lr": 1e-3})
    with pytest.raises(CheckpointError, match=r"another configuration \(differs in \['lr'\]\).*resume=False"):
        train(other, snap_dir, out)
    seen = []
    train(
        TrainConfig(**{**asdict(other), "steps": 2}),
        snap_dir,
        out,
        progress=lambda p: seen.append(p.step),
        resume=False,
    )
    assert seen == [1, 2]


def test_an_empty_training_selection_is_refused(snap_dir, tmp_path):
    snap = load_snapshot(snap_dir)
    with pytest.raises(Exception, match="no episodes"):
        train(TrainConfig(**{**asdict(CONFIG), "train_split": "test"}), snap, tmp_path / "x")


def test_keep_every_leaves_loadable_checkpoints_of_the_steps_on_the_way(snap_dir, tmp_path):
    from policy.runtime import load_policy

    out = train(TrainConfig(**{**asdict(CONFIG), "keep_every": 4}), snap_dir, tmp_path / "run")
    kept = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert kept == ["step-000004", "step-000008"]  # the last step is the run's own checkpoint
    step8 = out / "checkpoints" / "step-000008"
    assert json.loads((step8 / "config.json").read_text())["training"]["trained_steps"] == 8
    assert json.loads((out / "config.json").read_text())["training"]["trained_steps"] == 12
    assert load_policy(step8, task="stack").predict_batch([torch.zeros(64, 64, 3, dtype=torch.uint8).numpy()]).shape
    final, mid = weights(out), weights(step8)
    assert any(not torch.equal(final[k], mid[k]) for k in final)
    # the weights after 8 steps are those of a run that stops at 8
    short = train(TrainConfig(**{**asdict(CONFIG), "steps": 8}), snap_dir, tmp_path / "short")
    assert all(torch.equal(weights(short)[k], mid[k]) for k in mid)


def test_a_state_saved_before_a_setting_existed_resumes_with_that_setting_at_its_default(snap_dir, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(TrainingCancelled):
        train(CONFIG, snap_dir, out, progress=lambda p: p.step < 3)
    state = next((out / "training").glob("step-*")) / "state.json"
    meta = json.loads(state.read_text())
    del meta["config"]["keep_every"], meta["config"]["min_step_norm"]  # as an older code version saved it
    state.write_text(json.dumps(meta))
    seen = []
    train(CONFIG, snap_dir, out, progress=lambda p: seen.append(p.step))
    assert seen[0] == 4 and seen[-1] == CONFIG.steps
    with pytest.raises(CheckpointError, match="min_step_norm"):  # not at its default: another configuration
        train(TrainConfig(**{**asdict(CONFIG), "steps": 20, "min_step_norm": 0.05}), snap_dir, out)


def test_ema_writes_the_weights_moving_average_beside_the_unchanged_run_and_resumes_it(snap_dir, tmp_path):
    from policy.runtime import load_policy

    decay = 0.7
    averaged = TrainConfig(**{**asdict(CONFIG), "ema": decay})
    plain = train(TrainConfig(**{**asdict(CONFIG), "keep_every": 1}), snap_dir, tmp_path / "plain")
    out = train(averaged, snap_dir, tmp_path / "ema")
    # the average changes nothing in the training: the folder's weights are the plain run's
    assert all(torch.equal(weights(out)[k], weights(plain)[k]) for k in weights(plain))
    # out/ema holds e_1 = w_1, e_t = decay·e_(t-1) + (1 − decay)·w_t over the weights after each step
    steps = [weights(plain / "checkpoints" / f"step-{t:06d}") for t in range(1, CONFIG.steps)] + [weights(plain)]
    expected = dict(steps[0])
    for w in steps[1:]:
        expected = {k: decay * expected[k] + (1 - decay) * w[k] for k in expected}
    ema = weights(out / "ema")
    assert all(torch.allclose(ema[k], expected[k], atol=1e-6) for k in expected)
    assert any(not torch.allclose(ema[k], weights(out)[k]) for k in ema)
    curves = json.loads((out / "ema" / "curves.json").read_text())
    assert [s for s, _ in curves["val"]] == [4, 8, 12]  # its own validation curve
    assert curves["val"] != json.loads((out / "curves.json").read_text())["val"]
    frame = torch.zeros(64, 64, 3, dtype=torch.uint8).numpy()
    assert load_policy(out / "ema", task="stack").predict_batch([frame]).shape
    # a cancelled run resumes its average too, and ends where the uninterrupted one did
    resumed = tmp_path / "resumed"
    with pytest.raises(TrainingCancelled):
        train(averaged, snap_dir, resumed, progress=lambda p: p.step < 5)
    train(averaged, snap_dir, resumed)
    assert all(torch.equal(weights(resumed / "ema")[k], ema[k]) for k in ema)
    with pytest.raises(ValueError, match="ema 1.0 must be 0"):
        train(TrainConfig(**{**asdict(CONFIG), "ema": 1.0}), snap_dir, tmp_path / "x")
