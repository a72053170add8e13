"""pycolmap recovers the camera trajectory of a simulated demonstration video."""

import json

import numpy as np
import pytest

from core.flags import Thresholds
from core.trajectory import ate_rmse, path_length, read_tum
from sim.record import EpisodeConfig, record_episode
from workers.sfm import SfmOptions, reconstruct
from workers.video import write_frames


@pytest.mark.slow
def test_sfm_registers_and_tracks_a_simulated_episode(tmp_path):
    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="stack", seed=21), ep)
    meta = json.loads((ep / "meta.json").read_text())
    assert meta["aberrant"] is None
    gt = read_tum(ep / "groundtruth.txt")
    sampled = write_frames(ep / "video.mp4", tmp_path / "frames", every=3)
    result = reconstruct(
        tmp_path / "frames",
        [f.name for f in sampled],
        tmp_path / "sfm",
        SfmOptions(mask_path=ep / "tool_mask.png", max_num_features=2048),
    )
    assert result.registered_ratio >= 0.95, f"{len(result.poses)}/{len(sampled)} registered"
    names = [f.name for f in sampled if f.name in result.poses]
    est = np.array([result.poses[n][1] for n in names])
    true = np.array([gt.c[int(n[:6])] for n in names])
    ate, _ = ate_rmse(est, true)
    length = path_length(np.array([gt.c[f.index] for f in sampled]))
    assert ate < 0.01 * length, f"ATE {ate:.4f} m on a {length:.2f} m path"
    # self-calibration finds the simulated camera's focal length
    assert result.camera["params"][0] == pytest.approx(meta["intrinsics"]["fx"], rel=0.03)


def test_loop_pairs_cover_keyframes_beyond_the_window():
    from workers.sfm import loop_pairs

    names = [f"{i:06d}.jpg" for i in range(40)]
    pairs = loop_pairs(names, every=5, overlap=10)
    idx = [(int(a[:6]), int(b[:6])) for a, b in pairs]
    assert idx and all(j - i > 10 and i % 5 == 0 and j % 5 == 0 for i, j in idx)
    assert (0, 35) in idx and (0, 10) not in idx  # (0, 10) is inside the sequential window
    assert loop_pairs(names, every=0, overlap=10) == []


@pytest.mark.slow
def test_a_revisited_view_is_matched_across_the_loop(tmp_path):
    """Frames in order A..B..A: loop detection finds verified matches between the far-apart ends."""
    import sqlite3

    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="push", seed=23, width=320, height=240), ep)
    sampled = write_frames(ep / "video.mp4", tmp_path / "frames", every=3)
    names = [f.name for f in sampled]
    there_and_back = names[:30] + names[:30][::-1][1:]  # the camera returns to where it started
    import shutil

    loop_dir = tmp_path / "loop"
    loop_dir.mkdir()
    order = []
    for k, n in enumerate(there_and_back):
        shutil.copy(tmp_path / "frames" / n, loop_dir / f"{k:06d}.jpg")
        order.append(f"{k:06d}.jpg")
    result = reconstruct(
        loop_dir, order, tmp_path / "sfm", SfmOptions(mask_path=ep / "tool_mask.png", max_num_features=1024)
    )
    assert result.registered_ratio >= 0.95
    db = sqlite3.connect(tmp_path / "sfm" / "database.db")
    ids = dict(db.execute("SELECT name, image_id FROM images"))
    first, last = ids[order[0]], ids[order[55]]  # keyframes 0 and 55 show frames 0 and 3: the same view
    pair_id = min(first, last) * 2147483647 + max(first, last)
    rows = db.execute("SELECT rows FROM two_view_geometries WHERE pair_id = ?", (pair_id,)).fetchall()
    assert rows and rows[0][0] > 50, "keyframes 0 and 55 (the same view) were matched and verified"


def test_upsampling_before_sift_finds_more_features(tmp_path):
    """``first_octave=-1`` (``--upsample``) reaches COLMAP: more, finer keypoints per frame."""
    import sqlite3

    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="push", seed=29, width=320, height=240), ep)
    sampled = write_frames(ep / "video.mp4", tmp_path / "frames", every=10)[:6]
    names = [f.name for f in sampled]
    counts = {}
    for octave in (0, -1):
        work = tmp_path / f"sfm{octave}"
        reconstruct(tmp_path / "frames", names, work, SfmOptions(first_octave=octave, loop_keyframe_every=0))
        db = sqlite3.connect(work / "database.db")
        counts[octave] = db.execute("SELECT AVG(rows) FROM keypoints").fetchone()[0]
        db.close()
    assert counts[-1] > 1.5 * counts[0], counts


@pytest.mark.slow
def test_a_short_model_is_mapped_again_and_the_largest_kept(tmp_path):
    """Incremental mapping is not deterministic on several threads: a largest model below
    ``retry_below_ratio`` of the frames is mapped again with the next seed, and the run that
    registered most frames is the one returned."""
    import pycolmap

    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="push", seed=24, width=320, height=240), ep)
    sampled = write_frames(ep / "video.mp4", tmp_path / "frames", every=3)[:24]
    names = [f.name for f in sampled]
    mask = ep / "tool_mask.png"
    # a bar no model can clear (more than every frame): every attempt runs, the best one is kept
    opts = SfmOptions(mask_path=mask, max_num_features=1024, retry_below_ratio=1.01, mapping_attempts=3)
    result = reconstruct(tmp_path / "frames", names, tmp_path / "sfm", opts)
    assert result.seconds["mapping_attempts"] == 3
    runs = sorted((tmp_path / "sfm" / "sparse").iterdir())
    assert [r.name for r in runs] == ["0", "1", "2"]
    per_run = [max((pycolmap.Reconstruction(m).num_reg_images() for m in r.iterdir()), default=0) for r in runs]
    assert len(result.poses) == max(per_run) >= 0.9 * len(names), per_run
    assert result.seconds["mapping_first_registered"] == per_run[0]
    # at the default bar a model of (nearly) every frame is kept at once
    again = reconstruct(
        tmp_path / "frames", names, tmp_path / "sfm2", SfmOptions(mask_path=mask, max_num_features=1024)
    )
    assert again.seconds["mapping_attempts"] == 1 and again.registered_ratio >= 0.9


def test_a_frame_both_neighbours_contradict_is_found_and_a_real_turn_is_not():
    from core.geometry import rot_z
    from workers.sfm import contradicted_frames

    names = [f"{i:06d}.jpg" for i in range(8)]
    steady = {n: rot_z(np.radians(2.0 * i)) for i, n in enumerate(names)}
    assert contradicted_frames(steady, names, 25.0) == []
    spike = {**steady, names[3]: rot_z(np.radians(6.0 + 90.0))}
    assert contradicted_frames(spike, names, 25.0) == [names[3]]
    # a quick turn that goes on (its neighbours do not agree) is the demonstrator's, not the model's
    turning = {n: rot_z(np.radians(30.0 * i)) for i, n in enumerate(names)}
    assert contradicted_frames(turning, names, 25.0) == []
    # a frame without both neighbours registered is not judged
    del spike[names[2]]
    assert contradicted_frames(spike, names, 25.0) == []


@pytest.mark.slow
def test_a_frame_left_in_a_wrong_pose_is_localised_again(tmp_path):
    """A frame left turned 80° away from both neighbours, held by a few points (as incremental
    mapping sometimes leaves one), is localised again from its matches to its neighbours' points."""
    import pycolmap

    from core.geometry import rot_x, rotation_angle
    from workers.sfm import adjust_after_relocalising, relocalise_contradicted

    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="push", seed=24, width=320, height=240), ep)
    names = [f.name for f in write_frames(ep / "video.mp4", tmp_path / "frames", every=3)[:24]]
    opts = SfmOptions(mask_path=ep / "tool_mask.png", max_num_features=1024, relocalise_turn_deg=0)
    result = reconstruct(tmp_path / "frames", names, tmp_path / "sfm", opts)
    assert "relocalised_frames" not in result.seconds
    models = [pycolmap.Reconstruction(m) for r in (tmp_path / "sfm" / "sparse").iterdir() for m in r.iterdir()]
    rec = max(models, key=lambda r: r.num_reg_images())
    by_name = {im.name: im for im in rec.images.values() if im.has_pose}
    name = next(n for i, n in enumerate(names) if i >= 10 and {names[i - 1], n, names[i + 1]} <= set(by_name))
    image = by_name[name]
    before = {n: im.cam_from_world() for n, im in by_name.items()}
    assert relocalise_contradicted(rec, tmp_path / "sfm" / "database.db", names, 25.0, 2) == []

    wrong = before[name]
    wrong = pycolmap.Rigid3d(pycolmap.Rotation3d(rot_x(np.radians(80.0)) @ wrong.rotation.matrix()), wrong.translation)
    rec.frames[image.frame_id].set_cam_from_world(image.camera_id, wrong)
    kept = 0
    for k, p in enumerate(image.points2D):
        if p.has_point3D():
            if kept < 20:
                kept += 1
            else:
                rec.delete_observation(image.image_id, k)
    assert image.num_points3D == 20

    moved = relocalise_contradicted(rec, tmp_path / "sfm" / "database.db", names, 25.0, 2)
    assert moved == [name]
    after = {im.name: im.cam_from_world() for im in rec.images.values() if im.has_pose}
    back = rotation_angle(after[name].rotation.matrix() @ before[name].rotation.matrix().T)
    assert np.degrees(back) < 1.0, np.degrees(back)
    shift = np.linalg.norm(after[name].translation - before[name].translation)
    assert shift < 0.05 * np.linalg.norm(before[name].translation), shift
    assert image.num_points3D > 40
    for n in before:
        if n != name:
            assert np.allclose(after[n].rotation.matrix(), before[n].rotation.matrix())

    # the adjustment after relocalising: a focal length the mapping left 7 % off comes back (the
    # mapper's last adjustments ran while the frame was wrong), and a calibration held fixed stays
    camera = rec.cameras[image.camera_id]
    focal = camera.params[0]
    camera.params = [focal * 1.07, *camera.params[1:]]
    adjust_after_relocalising(rec, refine_intrinsics=False)
    assert rec.cameras[image.camera_id].params[0] == pytest.approx(focal * 1.07)
    adjust_after_relocalising(rec, refine_intrinsics=True)
    assert rec.cameras[image.camera_id].params[0] == pytest.approx(focal, rel=0.01)


@pytest.mark.slow
def test_the_global_mapper_recovers_a_lived_in_demo_from_the_devices_calibration(tmp_path):
    """The study's conditions (320×240, the device's intrinsics held fixed, the tool masked) in the
    lived-in look, on a demo whose incremental reconstruction took sideways translation for turning
    in session 13 (84° of direction error; docs/benchmarks.md): the global mapper, chosen through the
    pipeline's options, registers every frame and its labels' directions stay within the studio's."""
    from policy.metrics import step_terms, summarise
    from workers.datasets.episodes import from_sim_episode
    from workers.pipeline.offline import run_offline
    from workers.pipeline.options import PipelineOptions

    ep = tmp_path / "ep"
    record_episode(EpisodeConfig("push", seed=600_011, width=320, height=240, look="lived-in"), ep)
    cam = json.loads((ep / "meta.json").read_text())["intrinsics"]
    ws = tmp_path / "ws"
    run_offline(
        ep / "video.mp4",
        ws,
        PipelineOptions(mapper="global"),
        mask=ep / "tool_mask.png",
        intrinsics=[cam["fx"], cam["fy"], cam["cx"], cam["cy"]],
    )
    quality = json.loads((ws / "quality.json").read_text())
    assert quality["metrics"]["registered_ratio"] == 1.0
    assert quality["metrics"]["median_points_seen"] >= Thresholds().min_points_seen
    assert json.loads((ws / "reconstruction.json").read_text())["mapper"] == "global"
    episode = from_sim_episode(ep, workspace=ws)
    metrics = summarise([step_terms(episode.actions, episode.actions_gt)], bootstrap=2)
    assert metrics["direction_error_deg"]["value"] < 20, metrics["direction_error_deg"]
    assert metrics["rotation_error_deg"]["value"] < 0.2, metrics["rotation_error_deg"]


@pytest.mark.slow
def test_a_flat_coloured_demo_the_global_mapper_registers_whole_is_flagged_for_its_few_points(tmp_path):
    """The study's aberrant demo that slipped through the review in session 23 (push, seed
    690 010, textureless, lived-in): the global mapper registers every frame at a low reprojection
    error and its images are sharp enough to pass the texture flag, but each pose rests on a few
    dozen points, and its labels' directions were 55° off."""
    from workers.pipeline.offline import run_offline
    from workers.pipeline.options import PipelineOptions

    ep = tmp_path / "ep"
    record_episode(
        EpisodeConfig(
            "push", seed=690_010, split="train", width=320, height=240, aberrant="textureless", look="lived-in"
        ),
        ep,
    )
    cam = json.loads((ep / "meta.json").read_text())["intrinsics"]
    ws = tmp_path / "ws"
    report = run_offline(
        ep / "video.mp4",
        ws,
        PipelineOptions(mapper="global"),
        mask=ep / "tool_mask.png",
        intrinsics=[cam["fx"], cam["fy"], cam["cx"], cam["cy"]],
    )
    seen = json.loads((ws / "reconstruction.json").read_text())["points_seen"]
    assert len(seen) == report["registered"]
    (few,) = [f for f in report["flags"] if f["flag"] == "few_points"]
    names = [r["name"] for r in json.loads((ws / "frames.json").read_text())["frames"]]
    assert few["frames"] and all(seen[names[i]] < Thresholds().min_points_seen for i in few["frames"])
