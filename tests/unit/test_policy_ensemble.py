"""Several checkpoints acting as one (policy.ensemble), alone and through the robot controller."""

import numpy as np
import pytest

from policy.ensemble import EnsembleMismatch, EnsemblePolicy, combine_actions, load_ensemble
from policy.metrics import predict_episode
from policy.runtime import load_policy
from robot.controller import Refusal
from tests.helpers import armed_sim_controller, run_to_end
from tests.helpers import untrained_checkpoint as checkpoint

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("ensemble")
    return {
        "a": checkpoint(root / "a", 0),
        "b": checkpoint(root / "b", 1),
        "h2": checkpoint(root / "h2", 2, history=2),
        "stack": checkpoint(root / "stack", 3, task="stack"),
        "other-norm": checkpoint(root / "other", 4, norm={"median_step_norm": 0.4, "median_metric_step_m": 0.006}),
        "no-metric": checkpoint(root / "no-metric", 5, norm={"median_step_norm": 0.4}),
    }


def frames(n, seed=0):
    return list(np.random.default_rng(seed).integers(0, 256, (n, 48, 64, 3), dtype=np.uint8))


def test_the_ensemble_acts_on_its_members_mean(folders):
    images = frames(6)
    a, b = load_policy(folders["a"]).predict_batch(images), load_policy(folders["b"]).predict_batch(images)
    assert not np.allclose(a, b, atol=1e-3)  # two different nets, or the test proves nothing
    both = load_ensemble([folders["a"], folders["b"]], task="push").predict_batch(images)
    np.testing.assert_allclose(both[:, :3], (a[:, :3] + b[:, :3]) / 2, atol=1e-6)  # translation
    np.testing.assert_allclose(both[:, 9], (a[:, 9] + b[:, 9]) / 2, atol=1e-6)  # gripper probability
    # the rotation: the mean's direction, orthonormal again
    c1, c2 = both[:, 3:6], both[:, 6:9]
    np.testing.assert_allclose(np.linalg.norm(c1, axis=1), 1, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(c2, axis=1), 1, atol=1e-5)
    np.testing.assert_allclose((c1 * c2).sum(1), 0, atol=1e-5)
    mean_c1 = (a[:, 3:6] + b[:, 3:6]) / 2
    np.testing.assert_allclose(c1, mean_c1 / np.linalg.norm(mean_c1, axis=1, keepdims=True), atol=1e-5)
    # an ensemble of one is its member
    alone = load_ensemble([folders["a"]]).predict_batch(images)
    np.testing.assert_allclose(alone, a, atol=1e-6)


def test_combining_fixes_the_rotation_of_opposed_members():
    eye = [1, 0, 0, 0, 1, 0]
    turned = [0, 1, 0, -1, 0, 0]  # 90° about z
    out = combine_actions(np.array([[0.2, 0, 0, *eye, 1.0], [0.0, 0.4, 0, *turned, 0.0]]))
    np.testing.assert_allclose(out[:3], [0.1, 0.2, 0], atol=1e-6)
    assert out[9] == pytest.approx(0.5)
    half = np.array([1, 1, 0]) / np.sqrt(2)  # halfway between the two first columns: 45°
    np.testing.assert_allclose(out[3:6], half, atol=1e-6)
    np.testing.assert_allclose(out[6:9], [-half[1], half[0], 0], atol=1e-6)


def test_members_of_other_histories_step_by_step_as_offline(folders, synthetic_snapshot):
    from policy.snapshot import load_snapshot

    policy = load_ensemble([folders["a"], folders["h2"]], task="push")
    assert policy.history == 2
    episode = load_snapshot(synthetic_snapshot(2, 7, ("train", "test"))).select("test")[0]
    images = [episode.frame(t) for t in range(episode.steps)]
    offline = policy.predict_batch(images)
    online = np.stack([policy.predict(f) for f in images])
    np.testing.assert_allclose(online, offline, atol=1e-5)
    np.testing.assert_allclose(predict_episode(policy, episode, batch_size=3), offline, atol=1e-5)
    policy.reset()  # a new episode: the history member forgets its past frames
    np.testing.assert_allclose(policy.predict(images[0]), offline[0], atol=1e-5)


def test_members_of_other_normalisations_average_their_steps_in_metres(folders):
    # a: 0.006 m per 0.5 normalised (0.012 m per unit); other-norm: 0.006 m per 0.4 (0.015 m per unit)
    images = frames(5, seed=1)
    a, o = load_policy(folders["a"]).predict_batch(images), load_policy(folders["other-norm"]).predict_batch(images)
    both = load_ensemble([folders["a"], folders["other-norm"]], task="push")
    got = both.predict_batch(images)
    metres = (a[:, :3] * 0.012 + o[:, :3] * 0.015) / 2
    np.testing.assert_allclose(got[:, :3] * 0.012, metres, atol=1e-7)  # in the first member's units
    assert not np.allclose(got[:, :3], (a[:, :3] + o[:, :3]) / 2, atol=1e-4)  # not the plain mean
    assert both.config["median_step_norm"] == 0.5 and both.config["median_metric_step_m"] == 0.006
    np.testing.assert_allclose(both.predict(images[0]), got[0], atol=1e-6)  # step by step alike
    # the other way round: the first member's units again
    swapped = load_ensemble([folders["other-norm"], folders["a"]]).predict_batch(images)
    np.testing.assert_allclose(swapped[:, :3] * 0.015, metres, atol=1e-7)


def test_members_that_cannot_act_as_one_are_refused(folders):
    with pytest.raises(EnsembleMismatch, match="median_step_norm.*metric step"):
        load_ensemble([folders["a"], folders["no-metric"]])  # its units cannot be related to a's
    with pytest.raises(EnsembleMismatch, match="task"):
        load_ensemble([folders["a"], folders["stack"]])
    with pytest.raises(ValueError, match="stack"):  # the episode's task refuses the member itself
        load_ensemble([folders["a"], folders["stack"]], task="push")
    with pytest.raises(EnsembleMismatch, match="at least one"):
        load_ensemble([])
    with pytest.raises(EnsembleMismatch, match="at most"):
        EnsemblePolicy([load_policy(folders["a"])] * 9)


def test_an_ensemble_runs_through_the_controller_and_bad_ones_are_refused(folders, tmp_path):
    members = [{"kind": "checkpoint", "path": str(folders[k])} for k in ("a", "b")]
    with armed_sim_controller(tmp_path) as ctl:
        for bad, why in (
            ({"kind": "ensemble", "members": []}, "members"),
            ({"kind": "ensemble", "members": [members[0], {"kind": "replay", "path": "x"}]}, "checkpoints"),
            ({"kind": "ensemble", "members": [members[0], {"path": str(folders["stack"])}]}, "stack"),
            ({"kind": "ensemble", "members": [members[0], {"path": str(folders["no-metric"])}]}, "median_step_norm"),
            ({"kind": "ensemble", "members": [members[0], {"path": "/nowhere"}]}, "does not exist"),
            # counted before anything is fetched: these URLs would fail to download
            (
                {"kind": "ensemble", "members": [{"url": "http://127.0.0.1:9/p.tar", "sha256": "0" * 64}] * 9},
                "at most 8",
            ),
        ):
            with pytest.raises(Refusal) as refused:
                ctl.start_episode({"policy": bad, "seed": 3, "max_steps": 3})
            assert refused.value.status == 422 and why in refused.value.message, refused.value.message
        request = {"policy": {"kind": "ensemble", "members": members}, "seed": 3, "max_steps": 4}
        result = run_to_end(ctl, request)["result"]
        assert result["outcome"] == "max_steps" and result["steps"] == 4
        # the members' shared normalisation sets the step: 0.006 m per 0.5 normalised
        assert result["step_length_m"] == pytest.approx(0.012)
