"""Training may leave out a demonstrator's idle steps: pauses and tremor, but never a gripper change
or a turn on the spot."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.action import Action
from core.geometry import rot_z
from policy.dataset import SnapshotSteps, moving_steps
from policy.loss import bc_loss
from policy.snapshot import EpisodeData, load_snapshot, write_snapshot
from policy.synthetic import frame_for
from policy.train import TrainConfig


def vec(dx, angle=0.0, gripper=0) -> np.ndarray:
    return Action(dx=np.asarray(dx, float), dR=rot_z(angle), gripper=gripper).to_vector()


def test_moving_steps_keeps_motion_turns_and_gripper_changes():
    actions = np.stack(
        [
            vec([0.001, 0, 0]),  # tremor: idle
            vec([0, 0, 0.4]),  # moves
            vec([0.0, 0.002, 0], gripper=1),  # the gripper closes at t+1: kept though the tool is still
            vec([0, 0, 0], gripper=1),  # a pause with the jaws shut: idle
            vec([0, 0, 0.01], angle=np.radians(3), gripper=1),  # turns on the spot: kept
            vec([0, 0.03, 0.03], gripper=1),  # 0.042 long: idle at 0.05, moving at 0.03
        ]
    )
    np.testing.assert_array_equal(moving_steps(actions, 0.05), [False, True, True, False, True, False])
    np.testing.assert_array_equal(moving_steps(actions, 0.03), [False, True, True, False, True, True])


def test_training_steps_leave_out_idle_steps_only_when_asked(tmp_path):
    rng = np.random.default_rng(0)
    moving = [vec([0.3, 0, 0.5]), vec([0, 0, 0]), vec([0, 0.2, 0.4], gripper=1), vec([0.0005, 0, 0], gripper=1)]
    ep = EpisodeData(
        id="ep000",
        frames=np.stack([frame_for(60 + 30 * i, 100, rng) for i in range(4)]),
        actions=np.stack(moving).astype(np.float32),
        split="train",
        scene="room0",
        objects=["object0"],
        demo_id=0,
        scale=1.0,
        metric_scale_m=0.02,
        labels={"source": "synthetic"},
    )
    write_snapshot(tmp_path / "snap", [ep], {"task": "push"})
    episodes = load_snapshot(tmp_path / "snap").select("train")
    assert len(SnapshotSteps(episodes)) == 4
    steps = SnapshotSteps(episodes, min_step_norm=0.05)
    assert steps.index[:, 1].tolist() == [0, 2]
    frames, actions = steps.batch([0, 1])
    np.testing.assert_allclose(actions.numpy(), np.stack([moving[0], moving[2]]), atol=1e-6)
    np.testing.assert_array_equal(frames[1].permute(1, 2, 0).numpy(), steps.preprocess.small(episodes[0].frame(2)))

    # idle steps kept for the gripper head: every step is drawn, and ``moving`` marks the two that move
    kept = SnapshotSteps(episodes, min_step_norm=0.05, idle="gripper")
    assert kept.index[:, 1].tolist() == [0, 1, 2, 3] and kept.moving.tolist() == [True, False, True, False]
    with pytest.raises(ValueError, match="idle steps"):
        SnapshotSteps(episodes, min_step_norm=0.05, idle="skip")


def test_idle_rows_teach_the_gripper_and_nothing_else():
    torch.manual_seed(0)
    target = torch.from_numpy(np.stack([vec([0.3, 0, 0.5]), vec([0, 0, 0], gripper=1), vec([0, 0.2, 0.4])]))
    target = target.float()
    pred = {
        "translation": torch.randn(3, 3, requires_grad=True),
        "rotation": torch.randn(3, 6, requires_grad=True),
        "gripper_logit": torch.randn(3, requires_grad=True),
    }
    moving = torch.tensor([True, False, True])
    total, parts = bc_loss(pred, target, moving=moving)
    _, on_moving = bc_loss({k: v[moving] for k, v in pred.items()}, target[moving])
    _, on_all = bc_loss(pred, target)
    for name in ("l1", "l2", "direction", "rotation"):  # the motion terms: the moving rows' alone
        assert float(parts[name].detach()) == pytest.approx(float(on_moving[name].detach()))
    # the gripper: every row
    assert float(parts["gripper"].detach()) == pytest.approx(float(on_all["gripper"].detach()))
    total.backward()
    assert pred["translation"].grad[1].abs().sum() == 0 and pred["rotation"].grad[1].abs().sum() == 0
    assert pred["gripper_logit"].grad[1] != 0
    # a batch of idle rows only: the motion terms are zero, not NaN
    _, idle = bc_loss({k: v[~moving] for k, v in pred.items()}, target[~moving], moving=torch.tensor([False]))
    assert all(float(idle[n].detach()) == 0 for n in ("l1", "l2", "direction", "rotation"))
    assert float(idle["gripper"].detach()) > 0


def test_min_step_norm_out_of_range_is_refused():
    with pytest.raises(ValueError, match="min_step_norm"):
        TrainConfig(min_step_norm=1.5).checked()
    with pytest.raises(ValueError, match="idle_steps"):
        TrainConfig(idle_steps="skip").checked()
    from core.training import TrainingParamsError, check_train_params

    with pytest.raises(TrainingParamsError, match="idle_steps"):
        check_train_params({"dataset_id": 1, "idle_steps": "skip"})
    assert check_train_params({"dataset_id": 1, "idle_steps": "gripper"})["idle_steps"] == "gripper"


def test_a_slip_is_seen_but_its_motion_not_imitated(tmp_path):
    """DART's idea with the demonstrator's own corrections: the steps during which the hand slipped
    off course are marked in the episode and the snapshot, and training learns no motion from them
    (the correction that follows stays)."""
    import json

    from sim.record import EpisodeConfig, record_episode
    from workers.datasets.episodes import from_sim_episode

    record_episode(EpisodeConfig(task="push", seed=3, width=96, height=72, slips=0.5), tmp_path / "slips")
    record_episode(EpisodeConfig(task="push", seed=3, width=96, height=72), tmp_path / "plain")
    assert from_sim_episode(tmp_path / "plain").unimitated == []
    ep = from_sim_episode(tmp_path / "slips")
    marks = [f["slip"] for f in json.loads((tmp_path / "slips" / "meta.json").read_text())["frames"]]
    assert 0 < len(ep.unimitated) < 0.5 * len(ep.actions)
    every = 3  # 30 fps sampled at 10
    for k in range(len(ep.actions)):  # a step is unimitated iff the hand slipped between its two frames
        assert (k in ep.unimitated) == any(marks[k * every + 1 : (k + 1) * every + 1]), k
    write_snapshot(tmp_path / "snap", [ep], {"task": "push"})
    (loaded,) = load_snapshot(tmp_path / "snap").select("train")
    assert list(loaded.unimitated) == sorted(ep.unimitated)
    steps = SnapshotSteps([loaded])
    assert len(steps) == len(ep.actions) - len(ep.unimitated)
    assert not set(steps.index[:, 1].tolist()) & set(ep.unimitated)
    kept = SnapshotSteps([loaded], idle="gripper")  # kept for the gripper head, not for the motion
    assert len(kept) == len(ep.actions) and (~kept.moving).sum() == len(ep.unimitated)
    ep.unimitated = [len(ep.actions)]
    with pytest.raises(ValueError, match="unimitated steps must lie in"):
        write_snapshot(tmp_path / "bad", [ep], {"task": "push"})
