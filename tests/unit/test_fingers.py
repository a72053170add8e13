"""The fingertip detector: labels round-trip as COCO; a detector trained here on simulated frames
finds fingertips and the gripper state on other episodes; the CLI labels a video."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import coco
from sim.record import EpisodeConfig, record_episode
from tests.helpers import ROOT
from workers.fingers.detector import save
from workers.fingers.gripper import calibrate, states
from workers.fingers.sim_labels import frame_names, from_sim_episodes
from workers.fingers.train import evaluate, train


def test_coco_round_trip(tmp_path):
    labels = [
        coco.FingerLabel(
            "a.jpg", 240, 240, [(10.5, 20.25, "visible"), (30.0, 40.0, "occluded")], 1, "ann1", "2026-12-14T10:00:00Z"
        ),
        coco.FingerLabel("b.jpg", 240, 240, [(0.0, 0.0, "out_of_frame"), (99.0, 150.0, "visible")], 0, "ann2", ""),
    ]
    coco.write(tmp_path / "l.json", labels)
    data = json.loads((tmp_path / "l.json").read_text())
    assert data["categories"][0]["keypoints"] == ["left_tip", "right_tip"]
    assert data["annotations"][0]["keypoints"] == [10.5, 20.25, 2, 30.0, 40.0, 1]
    assert coco.read(tmp_path / "l.json") == labels


def test_gripper_threshold_and_hysteresis():
    d = np.array([60, 58, 61, 59, 20, 21, 45, 19, 22, 60, 62], dtype=float)  # one bad frame at 45
    g = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0])
    cal = calibrate(d, g)
    assert 22 < cal["threshold_px"] < 58
    s, low = states(d, np.ones(len(d)), cal, window=1)
    assert s.tolist() == g.tolist() and not low.any()
    with pytest.raises(ValueError, match="both states"):
        calibrate(d[:4], g[:4])


def test_a_grasp_as_wide_as_the_widest_labelled_one_reads_closed():
    """The fingers stopped wide by a wide object (stack's bricks: 36 of 150 lived-in demos read open
    all through their grasp in session 25): the hysteresis band may not push the closing point
    under the widest labelled closed frame, nor the opening point over the narrowest open one."""
    d = np.array([25, 26, 27, 30, 31, 38, 44, 52, 52, 52, 52, 52], dtype=float)  # 44: fingers opening
    g = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0])
    cal = calibrate(d, g)
    assert 38 < cal["threshold_px"] < 44
    assert cal["threshold_px"] - cal["hysteresis_px"] > 38 and cal["threshold_px"] + cal["hysteresis_px"] < 44
    for grasp, opening in ((38.0, 44.0), (25.0, 52.0)):
        seq = np.array([52.0] * 5 + [grasp] * 10 + [opening] + [52.0] * 4)
        s, _ = states(seq, np.ones(len(seq)), cal, window=1)
        assert s.tolist() == [0] * 5 + [1] * 10 + [0] * 5, (grasp, s.tolist())


@pytest.fixture(scope="module")
def detector(tmp_path_factory, sim_videos):
    root = tmp_path_factory.mktemp("fingers")
    labels_path = from_sim_episodes([sim_videos["stack"], sim_videos["push"]], root / "train", every=4)
    labels = coco.read(labels_path)
    ckpt = train(labels, root / "train", steps=800, batch=12)
    save(ckpt, root / "model.pt")
    held_out = root / "held-out-episode"
    record_episode(EpisodeConfig(task="stack", seed=77, split="heldout", width=320, height=240), held_out)
    test_path = from_sim_episodes([held_out], root / "test", every=3)
    return ckpt, root, labels, coco.read(test_path), held_out


@pytest.mark.slow
def test_detector_beats_the_bar_on_held_out_frames(detector):
    ckpt, root, labels, test, _ep = detector
    assert 100 <= len(labels) <= 200 and {lab.gripper for lab in labels} == {0, 1}
    m = evaluate(ckpt, test, root / "test")
    # a baseline that always answers the training frames' mean tip positions
    mean = np.mean([[t[:2] for t in lab.tips] for lab in labels], axis=0)
    visible = [(np.array(t[:2]), k) for lab in test for k, t in enumerate(lab.tips) if t[2] == "visible"]
    baseline = np.mean([np.linalg.norm(p - mean[k]) < 5 for p, k in visible])
    assert m["pck5"] >= max(0.7, baseline + 0.3), (m, baseline)
    assert m["mean_error_px"] < 6.0, m
    assert m["gripper_accuracy"] >= 0.9, m


@pytest.mark.slow
def test_only_the_chosen_frames_are_written(detector, tmp_path):
    """The study picks its 155 labelled frames by name before any is written (bench.study
    spread_labels), so only those reach the disk: the names match what would be written, and the
    chosen frames' labels are the same as when every frame is written."""
    _ckpt, root, _labels, test, ep = detector
    names = frame_names([ep], every=3)
    assert names == [lab.file_name for lab in test]
    chosen = set(names[1::7])
    few = coco.read(from_sim_episodes([ep], tmp_path / "few", every=3, only=chosen))
    assert {lab.file_name for lab in few} == chosen
    assert sorted(p.name for p in (tmp_path / "few").glob("*.jpg")) == sorted(chosen)
    assert few == [lab for lab in test if lab.file_name in chosen]


@pytest.mark.slow
def test_cli_predicts_gripper_csv(detector, tmp_path):
    _ckpt, root, _labels, _test, ep = detector
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "fingers",
            "predict",
            "--model",
            str(root / "model.pt"),
            str(ep / "video.mp4"),
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(tmp_path / "gripper.csv")))
    meta = json.loads((ep / "meta.json").read_text())
    assert list(rows[0]) == ["stamp", "state", "confidence", "left_u", "left_v", "right_u", "right_v"]
    assert len(rows) == len(meta["frames"])
    truth = np.array([f["gripper"] for f in meta["frames"]])
    pred = np.array([int(r["state"]) for r in rows])
    assert np.mean(truth == pred) >= 0.9


@pytest.mark.slow
def test_pipeline_fingers_stage_labels_actions(detector, tmp_path):
    """With a detector, the fingers stage labels every sampled frame and the actions carry g_{t+1}."""
    from workers.pipeline.stages import StageContext, StageInputs, fingers, frames, probe

    _ckpt, root, _labels, _test, ep = detector
    ctx = StageContext(tmp_path, StageInputs(video=ep / "video.mp4", finger_model=root / "model.pt"))
    probe(ctx)
    frames(ctx)
    summary = fingers(ctx)
    grip = json.loads((tmp_path / "gripper.json").read_text())["frames"]
    sampled = json.loads((tmp_path / "frames.json").read_text())["frames"]
    assert len(grip) == len(sampled) and summary["closed"] == sum(g["state"] for g in grip)
    meta = json.loads((ep / "meta.json").read_text())
    truth = [meta["frames"][f["index"]]["gripper"] for f in sampled]
    assert np.mean(np.array(truth) == np.array([g["state"] for g in grip])) >= 0.9
    # the actions stage, on that gripper.json, gives the action at t the state at t+1 (the poses are
    # the simulator's, written as the reconstruct stage writes them: this test is about the gripper)
    from core.trajectory import read_tum
    from workers.pipeline.stages import actions

    gt = read_tum(ep / "groundtruth.txt")
    ctx.write_json(
        "reconstruction.json",
        {
            "names": [f["name"] for f in sampled],
            "camera": {},
            "reprojection_px": 0.5,
            "track_length": 10.0,
            "poses": {f["name"]: {"R": gt.R[f["index"]].tolist(), "c": gt.c[f["index"]].tolist()} for f in sampled},
        },
    )
    summary = actions(ctx)
    assert summary["segments"] == 1 and summary["steps"] == len(sampled) - 1
    rows = list(csv.DictReader(open(tmp_path / "actions.csv")))
    assert [int(r["gripper"]) for r in rows] == [g["state"] for g in grip][1:]


@pytest.mark.parametrize("size", [(320, 240), (640, 480), (480, 854)])
def test_label_pixels_map_onto_the_detectors_frames(size):
    """A label in full-resolution pixels lands where the frames stage's 240×240 copy shows it."""
    import cv2

    from core.frames import SMALL, from_small, to_small

    w, h = size
    for u, v in ((10.0, 20.0), (w / 2 + 0.3, h / 3), (w - 12.0, h - 9.0)):
        img = np.zeros((h, w), np.float32)
        yy, xx = np.mgrid[0:h, 0:w]
        img[:] = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 3.0**2))  # a blob centred on (u, v)
        small = cv2.resize(img, (SMALL, SMALL), interpolation=cv2.INTER_AREA)
        ys, xs = np.mgrid[0:SMALL, 0:SMALL]
        cu, cv_ = (small * xs).sum() / small.sum(), (small * ys).sum() / small.sum()
        su, sv = to_small(u, v, size)
        assert abs(cu - su) < 0.15 and abs(cv_ - sv) < 0.15, (size, u, v, cu, cv_, su, sv)
        assert np.allclose(from_small(su, sv, size), (u, v))


def test_held_out_split_keeps_whole_demos_and_both_states():
    from workers.fingers.job import split

    labels = [coco.FingerLabel(f"{i}.jpg", 240, 240, [(1, 1, "visible"), (2, 2, "visible")], i % 2) for i in range(60)]
    demo_of = [i // 10 for i in range(60)]  # six demos of ten frames
    train_i, test_i = split(labels, demo_of, 0.2, seed=0)
    assert sorted(train_i + test_i) == list(range(60)) and 10 <= len(test_i) <= 20
    assert not {demo_of[i] for i in train_i} & {demo_of[i] for i in test_i}  # no demo on both sides
    assert {labels[i].gripper for i in train_i} == {0, 1}
    train_i, test_i = split(labels[:30], demo_of[:30], 0.2, seed=0)  # three demos: random frames
    assert len(test_i) == 6 and {demo_of[i] for i in train_i} == {0, 1, 2}


def full_resolution_labels(episodes, out, every: int) -> Path:
    """COCO labels in the frames' own (full-resolution) pixels, as GET /api/labels/export gives
    them, with the frames written at full size beside them."""
    import cv2

    from core.video import frames

    out.mkdir(parents=True, exist_ok=True)
    labels = []
    for ep in episodes:
        meta = json.loads((ep / "meta.json").read_text())
        for k, (_i, _stamp, img) in enumerate(frames(ep / "video.mp4")):
            if k % every:
                continue
            name = f"{ep.name}_{k:05d}.jpg"
            cv2.imwrite(str(out / name), np.ascontiguousarray(img[..., ::-1]))
            rec = meta["frames"][k]
            tips = [(t["u"], t["v"], t["visibility"]) for t in rec["fingertips"]]
            labels.append(coco.FingerLabel(name, meta["width"], meta["height"], tips, rec["gripper"]))
    coco.write(out / "labels.json", labels)
    return out / "labels.json"


@pytest.mark.slow
def test_cli_trains_on_full_resolution_labels_and_labels_small_frames_right(sim_videos, tmp_path):
    """``demoat fingers train`` on 640×480 labels, then ``predict`` on another video: the gripper
    threshold is compared in the same (small-frame) pixels it was calibrated in."""
    held_out = sim_videos["stack"]
    eps = []
    for task, seed in (("stack", 41), ("push", 42)):
        eps.append(tmp_path / task)
        record_episode(EpisodeConfig(task=task, seed=seed, width=640, height=480), eps[-1])
    labels = full_resolution_labels(eps, tmp_path / "labels", every=8)
    train_run = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "fingers",
            "train",
            "--labels",
            str(labels),
            "--out",
            str(tmp_path / "full.pt"),
            "--steps",
            "300",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert train_run.returncode == 0, train_run.stderr
    assert "gripper accuracy" in train_run.stdout
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "fingers",
            "predict",
            "--model",
            str(tmp_path / "full.pt"),
            str(held_out / "video.mp4"),
            "--out",
            str(tmp_path / "pred"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(tmp_path / "pred" / "gripper.csv")))
    truth = np.array([f["gripper"] for f in json.loads((held_out / "meta.json").read_text())["frames"]])
    pred = np.array([int(r["state"]) for r in rows])
    assert 0 < pred.sum() < len(pred), "one state for every frame"
    assert np.mean(truth == pred) >= 0.85


def test_cli_labels_from_sim_writes_small_frame_labels(sim_videos, tmp_path):
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "fingers",
            "labels-from-sim",
            str(sim_videos["push"]),
            "--out",
            str(tmp_path),
            "--every",
            "10",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    labels = coco.read(tmp_path / "labels.json")
    meta = json.loads((sim_videos["push"] / "meta.json").read_text())
    assert len(labels) == -(-len(meta["frames"]) // 10) and f"{len(labels)} labelled frames" in run.stdout
    first = meta["frames"][0]["fingertips"][0]
    from core.frames import to_small

    assert np.allclose(labels[0].tips[0][:2], to_small(first["u"], first["v"], (meta["width"], meta["height"])))
    assert all((tmp_path / lab.file_name).exists() and lab.width == lab.height == 240 for lab in labels)
