"""Test-time crops (policy.runtime): a policy acting on the mean action of several crops of each frame."""

import numpy as np
import pytest

from policy.ensemble import load_ensemble
from policy.preprocess import crop_offsets
from policy.runtime import action_vectors, combine_actions, load_policy
from robot.controller import Refusal
from tests.helpers import armed_sim_controller, run_to_end
from tests.helpers import untrained_checkpoint as checkpoint

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("test-crops")
    return {"a": checkpoint(root / "a", 0), "b": checkpoint(root / "b", 1), "h2": checkpoint(root / "h2", 2, history=2)}


def frames(n, seed=0):
    return list(np.random.default_rng(seed).integers(0, 256, (n, 48, 64, 3), dtype=np.uint8))


def test_the_crops_are_the_centre_then_the_extremes_of_trainings_random_crop():
    assert crop_offsets(8, 1) == [(4, 4)]
    five = crop_offsets(8, 5)
    assert five[0] == (4, 4) and set(five[1:]) == {(0, 0), (0, 8), (8, 0), (8, 8)}
    nine = crop_offsets(7, 9)
    assert len(set(nine)) == 9 and {y for y, _ in nine} == {0, 3, 7} and (3, 3) in nine
    for bad in (0, 2, 4):
        with pytest.raises(ValueError, match="test crops must be one of"):
            crop_offsets(8, bad)


def test_the_preprocessing_cuts_each_offsets_crop_of_each_frame(folders):
    pre = load_policy(folders["a"]).preprocess
    images = frames(2)
    offsets = crop_offsets(pre.size - pre.crop, 5)
    got = pre(images, offsets)
    assert got.shape == (2 * 5, 3, pre.crop, pre.crop)
    full = pre.normalise(pre.small_tensor(images))
    for i in range(2):
        for k, (y, x) in enumerate(offsets):
            want = full[i, :, y : y + pre.crop, x : x + pre.crop]
            np.testing.assert_allclose(got[i * 5 + k].numpy(), want.numpy(), atol=1e-5)
    # the centre alone, as before
    np.testing.assert_allclose(pre(images).numpy(), got[[0, 5]].numpy(), atol=0)


def test_the_policy_acts_on_its_crops_mean_step_by_step_as_offline(folders):
    images = frames(5)
    one = load_policy(folders["a"])
    five = load_policy(folders["a"], test_crops=5)
    assert five.config["test_crops"] == 5 and one.config["test_crops"] == 1
    # by hand: the net on each crop alone, then combined as an ensemble's members are
    pre = one.preprocess
    per_crop = [action_vectors(one._outputs(pre(images, [o]))).numpy() for o in crop_offsets(pre.size - pre.crop, 5)]
    want = combine_actions(np.stack(per_crop))
    offline = five.predict_batch(images)
    np.testing.assert_allclose(offline, want, atol=1e-5)
    assert not np.allclose(offline, one.predict_batch(images), atol=1e-4)  # the crops change the action
    np.testing.assert_allclose(np.stack([five.predict(f) for f in images]), offline, atol=1e-5)
    # with history, each crop sees its own crops of the earlier frames
    h2 = load_policy(folders["h2"], test_crops=9)
    offline = h2.predict_batch(images)
    np.testing.assert_allclose(np.stack([h2.predict(f) for f in images]), offline, atol=1e-5)
    h2.reset()
    np.testing.assert_allclose(h2.predict(images[0]), offline[0], atol=1e-5)
    # an ensemble's members each take the crops
    both = load_ensemble([folders["a"], folders["b"]], test_crops=5)
    b5 = load_policy(folders["b"], test_crops=5).predict_batch(images)
    np.testing.assert_allclose(
        both.predict_batch(images), combine_actions(np.stack([five.predict_batch(images), b5])), atol=1e-5
    )
    assert both.config["test_crops"] == 5


def test_the_controller_takes_test_crops_and_refuses_other_counts(folders, tmp_path):
    with armed_sim_controller(tmp_path) as ctl:
        for bad in (3, 0, True, 0.5, "five"):
            with pytest.raises(Refusal) as refused:
                ctl.start_episode({"policy": {"path": str(folders["a"]), "test_crops": bad}, "seed": 3, "max_steps": 3})
            assert refused.value.status == 422 and "test_crops" in refused.value.message, refused.value.message
        for source in (
            {"path": str(folders["a"]), "test_crops": 5},
            {
                "kind": "ensemble",
                "members": [{"path": str(folders["a"])}, {"path": str(folders["b"])}],
                "test_crops": 9,
            },
        ):
            episode = run_to_end(ctl, {"policy": source, "seed": 3, "max_steps": 3})
            assert episode["result"]["outcome"] == "max_steps", episode
            assert episode["result"]["policy"]["test_crops"] == source["test_crops"], episode["result"]["policy"]
