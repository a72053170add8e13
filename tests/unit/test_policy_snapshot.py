"""Dataset snapshots: write → load, content hash, disjoint splits, nested fractions, bad input refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.action import ACTION_LAYOUT
from policy.snapshot import EpisodeData, SnapshotError, assign_splits, episode_rank, load_snapshot, write_snapshot
from policy.synthetic import synthetic_episodes


@pytest.fixture(scope="module")
def snapshot_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("snap") / "s"
    episodes = synthetic_episodes(40, steps=2, splits=("train", "train", "val", "test"))
    episodes[0].actions_gt = episodes[0].actions + 0.01
    write_snapshot(folder, episodes, {"task": "stack", "seed": 7, "selection": {"scenes": ["room0"]}})
    return folder


def test_round_trip_keeps_frames_actions_and_metadata(snapshot_dir):
    snap = load_snapshot(snapshot_dir, verify=True)
    source = synthetic_episodes(40, steps=2, splits=("train", "train", "val", "test"))
    assert snap.task == "stack" and snap.manifest["action_layout"] == list(ACTION_LAYOUT)
    assert snap.manifest["selection"] == {"scenes": ["room0"]}
    ep = snap.episodes[1]
    np.testing.assert_array_equal(ep.actions(), source[1].actions)
    # JPEG at quality 95 (of frames with pixel noise): close to the array written, not bit-exact
    assert np.abs(ep.frame(0).astype(int) - source[1].frames[0]).mean() < 6
    np.testing.assert_allclose(snap.episodes[0].actions(ground_truth=True), source[0].actions + 0.01, atol=1e-6)
    with pytest.raises(SnapshotError, match="actions_gt"):
        ep.actions(ground_truth=True)
    assert snap.normalisation["median_metric_step_m"] == pytest.approx(
        np.median(
            np.concatenate([np.linalg.norm(e.actions[:, :3], axis=1) * 0.02 for e in source if e.split == "train"])
        )
    )


def test_splits_are_disjoint_and_fractions_nested(snapshot_dir):
    snap = load_snapshot(snapshot_dir)
    ids = {s: {e.id for e in snap.select(s)} for s in ("train", "val", "test")}
    assert not (ids["train"] & ids["val"]) and not (ids["train"] & ids["test"]) and not (ids["val"] & ids["test"])
    assert sum(map(len, ids.values())) == 40
    assert snap.counts() == {s: len(ids[s]) for s in ids}
    nested = [{e.id for e in snap.select("train", f)} for f in (0.1, 0.25, 0.5, 1.0)]
    assert all(a <= b for a, b in zip(nested, nested[1:], strict=False))
    assert len(nested[0]) < len(nested[2]) < len(nested[3]) == 20
    # ranks are seeded per episode id: another seed orders them differently, the same seed the same
    assert [episode_rank(7, f"ep{i:03d}") for i in range(5)] == [e.rank for e in snap.episodes[:5]]
    assert episode_rank(8, "ep000") != episode_rank(7, "ep000")


def test_an_altered_file_fails_verification(tmp_path):
    write_snapshot(tmp_path / "s", synthetic_episodes(2, steps=2), {"task": "push"})
    snap = load_snapshot(tmp_path / "s", verify=True)
    path = snap.episodes[0].folder / "actions.npy"
    a = np.load(path)
    a[0, 0] += 1
    np.save(path, a)
    with pytest.raises(SnapshotError, match="altered"):
        load_snapshot(tmp_path / "s", verify=True)


def test_an_empty_split_is_refused_with_counts(tmp_path):
    write_snapshot(tmp_path / "s", synthetic_episodes(2, steps=2), {"task": "push"})
    with pytest.raises(SnapshotError, match=r"'test'.*no episodes.*'train': 2"):
        load_snapshot(tmp_path / "s").select("test")
    with pytest.raises(SnapshotError, match="fraction"):
        load_snapshot(tmp_path / "s").select("train", 0)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda eps, meta: eps.clear(), "no episodes"),
        (lambda eps, meta: [setattr(e, "split", "val") for e in eps], "train split is empty"),
        (lambda eps, meta: setattr(eps[0], "frames", eps[0].frames[:, :100]), r"\(240, 240, 3\)"),
        (lambda eps, meta: setattr(eps[0], "actions", eps[0].actions[:, :9]), "actions must be"),
        (lambda eps, meta: setattr(eps[1], "id", eps[0].id), "repeat"),
        (lambda eps, meta: meta.update(task="fold"), "task"),
        (lambda eps, meta: setattr(eps[0], "split", "holdout"), "split"),
    ],
)
def test_bad_input_is_refused_and_nothing_written(tmp_path, change, message):
    eps, meta = synthetic_episodes(2, steps=2), {"task": "push"}
    change(eps, meta)
    with pytest.raises(SnapshotError, match=message):
        write_snapshot(tmp_path / "s", eps, meta)
    assert not (tmp_path / "s").exists()


def test_a_snapshot_of_another_layout_is_refused(tmp_path):
    write_snapshot(tmp_path / "s", synthetic_episodes(1, steps=2), {"task": "push"})
    manifest = json.loads((tmp_path / "s" / "manifest.json").read_text())
    manifest["action_layout"] = manifest["action_layout"][:9]
    (tmp_path / "s" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SnapshotError, match="action layout"):
        load_snapshot(tmp_path / "s")


def test_frames_given_as_jpeg_paths_are_copied_byte_for_byte(tmp_path):
    write_snapshot(tmp_path / "a", synthetic_episodes(1, steps=2), {"task": "push"})
    src = load_snapshot(tmp_path / "a").episodes[0]
    ep = EpisodeData(id="copy", frames=[src.frame_path(0), src.frame_path(1)], actions=src.actions(), split="train")
    write_snapshot(tmp_path / "b", [ep], {"task": "push", "id": "copied"})
    snap = load_snapshot(tmp_path / "b", verify=True)
    assert snap.id == "copied"
    assert snap.episodes[0].frame_path(1).read_bytes() == src.frame_path(1).read_bytes()


def test_held_out_scenes_and_objects_go_to_test_and_the_rest_splits_at_random():
    eps = synthetic_episodes(60, steps=1)
    assign_splits(eps, test_scenes=["room2"], test_objects=["object1"], val_fraction=0.25, seed=3)
    test = [e for e in eps if e.split == "test"]
    assert all(e.scene == "room2" or "object1" in e.objects for e in test)
    rest = [e for e in eps if e.scene != "room2" and "object1" not in e.objects]
    assert rest and all(e.split in ("train", "val") for e in rest)
    assert 0 < sum(e.split == "val" for e in rest) < len(rest)
    again = assign_splits(
        synthetic_episodes(60, steps=1), test_scenes=["room2"], test_objects=["object1"], val_fraction=0.25, seed=3
    )
    assert [e.split for e in again] == [e.split for e in eps]
