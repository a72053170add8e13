"""Offline metrics: BC-MSE as docs/policy.md defines it, random actions by the same code, angles,
gripper F1 and bootstrap intervals."""

from __future__ import annotations

import numpy as np
import pytest

from core.action import Action
from core.geometry import rot_x, rot_z
from policy.metrics import evaluate, random_actions, step_terms, summarise
from policy.snapshot import load_snapshot

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def snap_dir(synthetic_snapshot):
    return synthetic_snapshot(6, steps=5, splits=("train", "train", "test"))


class Oracle:
    """Predicts the recorded actions of a snapshot's frames (looked up by the frame's pixels)."""

    def __init__(self, snap, offset=None, flip_gripper_of=()):
        self.table = {}
        for e in snap.episodes:
            for t, a in enumerate(e.actions()):
                a = a.copy()
                if offset is not None:
                    a[:9] += offset
                if (e.id, t) in flip_gripper_of:
                    a[9] = 1 - a[9]
                self.table[e.frame(t).tobytes()] = a

    def predict_batch(self, frames):
        return np.stack([self.table[f.tobytes()] for f in frames])


def test_a_perfect_policy_scores_zero_and_random_actions_do_not(snap_dir):
    snap = load_snapshot(snap_dir)
    report = evaluate(Oracle(snap), snap, "test", bootstrap=200)
    assert report["episodes"] == 2 and report["steps"] == 10
    assert report["bc_mse"]["value"] == pytest.approx(0, abs=1e-10)
    assert report["gripper_accuracy"]["value"] == 1 and report["gripper_f1"]["value"] == 1
    assert report["direction_error_deg"]["value"] < 0.01 and report["rotation_error_deg"]["value"] < 0.01
    assert report["speed_ratio"]["value"] == pytest.approx(1)
    assert report["random"]["bc_mse"]["value"] > 0.2
    assert report["random_over_model_bc_mse"] > 1e6


def test_bc_mse_is_the_mean_squared_error_of_the_nine_motion_entries(snap_dir):
    snap = load_snapshot(snap_dir)
    offset = np.array([0.1, 0, 0, 0, 0, 0, 0, 0, 0.3])
    flips = {(snap.select("test")[0].id, 0)}
    report = evaluate(Oracle(snap, offset, flips), snap, "test", bootstrap=200)
    assert report["bc_mse"]["value"] == pytest.approx((0.1**2 + 0.3**2) / 9, rel=1e-5)  # gripper left out
    assert report["translation_mse"]["value"] == pytest.approx(0.1**2 / 3, rel=1e-5)
    assert report["gripper_accuracy"]["value"] == pytest.approx(9 / 10)
    lo, hi = report["gripper_accuracy"]["ci95"]
    assert lo < 0.9 <= hi <= 1.0  # one of two episodes has the error: the bootstrap sees it


def test_the_speed_ratio_is_the_predicted_steps_length_over_the_recorded():
    true = np.zeros((4, 10))
    true[:, 3] = true[:, 7] = 1  # identity rotations
    true[:3, 0] = [0.2, 0.4, 0.6]  # three moving steps, one still
    pred = true.copy()
    pred[:3, :3] = [[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3]]  # half as long, whatever the direction
    pred[3, 0] = 0.5  # moving where the recording stood still: not counted
    report = summarise([step_terms(pred, true)], bootstrap=10)
    assert report["speed_ratio"]["value"] == pytest.approx(0.5)


def test_angles_in_degrees():
    true = np.stack(
        [
            Action(dx=np.array([1.0, 0, 0]), dR=np.eye(3)).to_vector(),
            Action(dx=np.array([0, 0, 1.0]), dR=rot_x(0.2)).to_vector(),
        ]
    )
    pred = np.stack(
        [
            Action(dx=np.array([1.0, 1.0, 0]), dR=rot_z(np.radians(30))).to_vector(),
            Action(dx=np.array([0, 0, 2.0]), dR=rot_x(0.2)).to_vector(),
        ]
    )
    terms = step_terms(pred, true)
    np.testing.assert_allclose(terms["direction_error_deg"], [45, 0], atol=1e-6)
    np.testing.assert_allclose(terms["rotation_error_deg"], [30, 0], atol=1e-5)


def test_random_actions_are_in_the_unit_ball_with_rotations():
    a = random_actions(2000, seed=1)
    assert (np.linalg.norm(a[:, :3], axis=1) <= 1 + 1e-6).all()
    assert np.mean(np.linalg.norm(a[:, :3], axis=1) ** 2) == pytest.approx(3 / 5, abs=0.03)
    np.testing.assert_allclose(np.linalg.norm(a[:, 3:6], axis=1), 1, atol=1e-5)
    np.testing.assert_allclose((a[:, 3:6] * a[:, 6:9]).sum(1), 0, atol=1e-5)
    assert not np.array_equal(a, random_actions(2000, seed=2))


def test_a_change_of_gripper_one_step_off_is_forgiven_only_by_the_one_step_f1():
    """Closed from step 3 on; predicted from step 4 (a step late), and a spurious close at step 8
    of a later open stretch: strict F1 counts both, the one-step F1 only the spurious one."""
    true = np.zeros((12, 10))
    true[:, 3] = true[:, 7] = 1  # identity rotation
    pred = true.copy()
    true[3:7, 9] = 1  # closed at steps 3–6, open again from 7
    pred[4:7, 9] = 1  # one step late
    pred[10, 9] = 1  # wrong: three steps from the nearest change
    s = summarise([step_terms(pred, true)], bootstrap=10)
    # strict: tp 3 (4, 5, 6), fn 1 (3), fp 1 (10) → 6 / 8
    assert s["gripper_f1"]["value"] == pytest.approx(6 / 8)
    # one step: step 3 forgiven (its neighbour's label is open); step 10 is not → tp 3, fp 1 → 6 / 7
    assert s["gripper_f1_one_step"]["value"] == pytest.approx(6 / 7)
    assert summarise([step_terms(true, true)], bootstrap=10)["gripper_f1_one_step"]["value"] == 1
