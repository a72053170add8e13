"""Structure from motion with pycolmap: SIFT with the grabber masked out, one shared camera,
sequential matching, incremental or global mapping; the largest model is kept."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pycolmap

from core.geometry import camera_to_world_from_colmap

# COLMAP's INFO lines drown progress bars and worker logs; warnings and errors still show.
pycolmap.logging.minloglevel = int(os.environ.get("DEMOAT_COLMAP_LOG_LEVEL", "1"))


@dataclass
class SfmOptions:
    # Known intrinsics (a calibrated device): the model's params — PINHOLE fx fy cx cy, OPENCV the same
    # and k1 k2 p1 p2, FULL_OPENCV k1 k2 p1 p2 k3 k4 k5 k6 — held fixed unless refine_intrinsics;
    # else (None) SIMPLE_RADIAL self-calibrated from a focal length guessed from the image size.
    camera_model: str = "SIMPLE_RADIAL"
    camera_params: list[float] | None = None
    refine_intrinsics: bool = True
    max_image_size: int = 1024
    max_num_features: int = 4096
    # SIFT from the image at its own size; COLMAP's default (-1) upsamples it ×2 first, which
    # doubles the cost of a 640×480 demo for features the trajectory does not need (docs/benchmarks.md)
    first_octave: int = 0
    overlap: int = 10  # sequential matching window
    quadratic_overlap: bool = True
    # Loop detection without a vocabulary tree (none can be downloaded here): every n-th frame is a
    # keyframe, and keyframes further apart than the sequential window are matched too, so a
    # demonstrator who comes back to an earlier view closes the loop. 0 turns it off.
    loop_keyframe_every: int = 5
    # ... and at most this many keyframe pairs per frame: all pairs of keyframes grow with the
    # square of the length (a 60 s demo would match 7000), so long videos space their keyframes out
    loop_pairs_per_frame: float = 2.0
    mapper: str = "incremental"  # or "global"
    mask_path: Path | None = None  # one mask for the camera: black pixels get no features
    num_threads: int = -1
    random_seed: int = 0
    # Incremental mapping: a global bundle adjustment each time the model grows by this ratio
    ba_global_ratio: float = 1.4  # COLMAP: 1.1; the final global adjustment still runs
    # Incremental mapping stops after max(mapping_min_seconds, mapping_seconds_per_frame × frames) and
    # keeps the models it has (the quality flags then say what is missing): footage without parallax
    # makes the mapper start model after model. Real and simulated video map in 0.1–0.35 s a frame on
    # 2 loaded cores, so the limit only stops a runaway (docs/benchmarks.md, "Reconstruction time on
    # real video"). COLMAP checks it between steps: an initial-pair search under way finishes first.
    mapping_seconds_per_frame: float = 1.5
    mapping_min_seconds: int = 60
    # Reconstruction is not repeatable (the features and matches vary), and the initial pair decides how far
    # a model grows: the same clean simulated clip registered 100 % of its frames in most runs and
    # 63 % in one. When the largest model holds fewer than this share of the frames, map again with
    # the next seed, up to ``mapping_attempts`` times in all, and keep the model with the most frames
    # (not after a run stopped at its time limit: that limit is for runaways). On some databases one
    # seed falls short where the next maps whole (3 of 24 databases of that clip at seed 0; two
    # seeds in a row once, in CI): three seeds in all (docs/pipeline.md)
    retry_below_ratio: float = 0.9
    mapping_attempts: int = 3
    # Incremental mapping now and then leaves one frame in a pose both its neighbours contradict:
    # on the suite's clean simulated clip, frame 11 turned 73–95° away from frames 10 and 12, which
    # agree with each other within 1.4°, in 2 of 8 pipeline runs and 6 of 7 seeds mapping its database
    # again, held by 25–32 points where its neighbours hold 220. Such a frame (turning more than
    # ``relocalise_turn_deg`` from both neighbours, which are within it of each other) is localised
    # again against the model's points that its matches to the ``relocalise_neighbours`` registered
    # frames on each side observe, and the new pose is kept when it holds at least twice the points
    # the old one did (and 30); then one global bundle adjustment, since the mapper's last ones ran
    # while the frame was wrong and left the focal length 6–8 % off (1.3–1.7° of orientation error
    # on that clip, 0.4° after). 0 turns it off.
    relocalise_turn_deg: float = 25.0
    relocalise_neighbours: int = 2


@dataclass
class SfmResult:
    image_names: list[str]
    poses: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (R_wc, c) for registered images
    camera: dict
    points: np.ndarray  # (P, 3)
    colors: np.ndarray  # (P, 3) uint8
    mean_reprojection_error: float
    mean_track_length: float
    seconds: dict[str, float] = field(default_factory=dict)
    points_seen: dict[str, int] = field(default_factory=dict)  # name -> 3D points a registered image observes

    @property
    def registered_ratio(self) -> float:
        return len(self.poses) / max(1, len(self.image_names))


def reconstruct(
    image_dir: Path,
    image_names: list[str],
    work_dir: Path,
    options: SfmOptions | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> SfmResult:
    """Reconstruct the images ``image_names`` (in sequence order) under ``image_dir``."""
    import time

    opts = options or SfmOptions()
    report = progress or (lambda _f, _m: None)
    work_dir = Path(work_dir)
    if work_dir.exists():
        shutil.rmtree(work_dir)  # a re-run starts clean: the stage is idempotent
    work_dir.mkdir(parents=True)
    db = work_dir / "database.db"
    seconds: dict[str, float] = {}

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = opts.camera_model
    if opts.camera_params is not None:
        reader.camera_params = ",".join(f"{v:.6f}" for v in opts.camera_params)
    if opts.mask_path is not None:
        reader.camera_mask_path = str(opts.mask_path)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = opts.max_image_size
    extraction.num_threads = opts.num_threads
    extraction.sift.max_num_features = opts.max_num_features
    extraction.sift.first_octave = opts.first_octave
    t = time.perf_counter()
    report(0.05, "extracting features")
    pycolmap.extract_features(
        db,
        image_dir,
        image_names=image_names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    seconds["features"] = time.perf_counter() - t

    t = time.perf_counter()
    report(0.3, "matching")
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = opts.overlap
    pairing.quadratic_overlap = opts.quadratic_overlap
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = opts.num_threads
    pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    seconds["matching"] = time.perf_counter() - t
    t = time.perf_counter()
    pairs = loop_pairs(image_names, opts.loop_keyframe_every, opts.overlap, opts.loop_pairs_per_frame)
    if pairs:
        report(0.45, f"loop detection: {len(pairs)} keyframe pairs")
        pair_file = work_dir / "loop_pairs.txt"
        pair_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        imported = pycolmap.ImportedPairingOptions()
        imported.match_list_path = str(pair_file)
        pycolmap.match_image_pairs(db, matching_options=matching, pairing_options=imported, device=pycolmap.Device.cpu)
    seconds["loop_matching"] = time.perf_counter() - t

    t = time.perf_counter()
    report(0.55, f"{opts.mapper} mapping")
    out = work_dir / "sparse"
    out.mkdir()
    if opts.mapper == "global":
        gopts = pycolmap.GlobalPipelineOptions()
        gopts.random_seed = opts.random_seed
        gopts.num_threads = opts.num_threads
        ba = gopts.mapper.bundle_adjustment  # refines the focal length and distortion by default
        ba.refine_focal_length = ba.refine_extra_params = opts.refine_intrinsics
        models = pycolmap.global_mapping(db, image_dir, out, gopts)
    elif opts.mapper == "incremental":
        models = {}
        for attempt in range(max(1, opts.mapping_attempts)):
            tried = _incremental_mapping(db, image_dir, out / str(attempt), image_names, opts, attempt, seconds)
            if attempt == 0:
                seconds["mapping_first_registered"] = _registered(tried)  # what one run alone would have kept
            if _registered(tried) > _registered(models):
                models = tried
            ratio = _registered(models) / max(1, len(image_names))
            seconds["mapping_attempts"] = attempt + 1
            if ratio >= opts.retry_below_ratio or attempt + 1 >= opts.mapping_attempts:
                break
            if seconds.get("mapping_stopped_at_limit"):
                break  # the limit stops a runaway: mapping it again would double its time, not mend it
            report(0.55, f"only {ratio:.0%} of the frames registered: mapping again with another seed")
    else:
        raise ValueError(f"mapper must be 'incremental' or 'global', not {opts.mapper!r}")
    seconds["mapping"] = time.perf_counter() - t
    if seconds.get("mapping_stopped_at_limit"):
        report(0.95, f"mapping stopped at its limit of {seconds['mapping_limit']:.0f} s; keeping what it has")
    if models and opts.relocalise_turn_deg > 0:
        largest = max(models.values(), key=lambda r: r.num_reg_images())
        moved = relocalise_contradicted(largest, db, image_names, opts.relocalise_turn_deg, opts.relocalise_neighbours)
        seconds["relocalised_frames"] = len(moved)
        if moved:
            report(0.95, f"localised {len(moved)} frame(s) again that their neighbours contradicted")
            adjust_after_relocalising(largest, opts.refine_intrinsics)
    report(0.95, "collecting the model")
    return _result(models, image_names, seconds)


def _registered(models: dict) -> int:
    return max((r.num_reg_images() for r in models.values()), default=0)


def _incremental_mapping(
    db: Path, image_dir: Path, out: Path, image_names: list[str], opts: SfmOptions, attempt: int, seconds: dict
) -> dict:
    """One incremental mapping run (seed ``random_seed + attempt``) into ``out``; its models."""
    import time

    out.mkdir()
    iopts = pycolmap.IncrementalPipelineOptions()
    iopts.num_threads = opts.num_threads
    iopts.random_seed = opts.random_seed + attempt
    iopts.ba_refine_focal_length = opts.refine_intrinsics
    iopts.ba_refine_extra_params = opts.refine_intrinsics
    if opts.camera_params is not None and not opts.refine_intrinsics:
        # COLMAP rejects a camera whose distortion parameters exceed max_extra_param (1.0) as
        # bogus — meant for a self-calibration gone wrong, but it also refuses every frame of a
        # known lens with a large coefficient (the TUM Kinect's k3 is 1.16): a calibration is trusted.
        iopts.max_extra_param = max(iopts.max_extra_param, 2 * max(map(abs, opts.camera_params[4:]), default=0))
    iopts.ba_global_frames_ratio = iopts.ba_global_points_ratio = opts.ba_global_ratio
    limit = max(opts.mapping_min_seconds, round(opts.mapping_seconds_per_frame * len(image_names)))
    iopts.max_runtime_seconds = int(limit)
    # models started (each a new initial pair: many when the footage has little parallax) and
    # frames registered across them: what makes the mapping's time vary from video to video
    inits, registered = [0], [0]

    def started() -> None:
        inits[0] += 1

    def grew() -> None:
        registered[0] += 1

    t = time.perf_counter()
    models = pycolmap.incremental_mapping(
        db, image_dir, out, iopts, initial_image_pair_callback=started, next_image_callback=grew
    )
    seconds["mapping_limit"] = limit
    if time.perf_counter() - t >= limit:
        seconds["mapping_stopped_at_limit"] = seconds.get("mapping_stopped_at_limit", 0) + 1
    seconds["mapping_models_started"] = seconds.get("mapping_models_started", 0) + inits[0]
    seconds["mapping_registrations"] = seconds.get("mapping_registrations", 0) + registered[0]
    return models


MIN_RELOCALISED_INLIERS = 30  # COLMAP's own bar for registering a frame (abs_pose_min_num_inliers)


def contradicted_frames(rotations: dict[str, np.ndarray], image_names: list[str], turn_deg: float) -> list[str]:
    """Frames (``image_names`` in sequence order; ``rotations`` name -> R_wc of the registered ones)
    that turn more than ``turn_deg`` from both neighbours while the neighbours are within it of each
    other: a camera cannot turn that far and back between two frames, so the frame's pose is wrong."""
    from core.geometry import rotation_angle

    def turn(a: str, b: str) -> float:
        return float(np.degrees(rotation_angle(rotations[a].T @ rotations[b])))

    out = []
    for prev, name, nxt in zip(image_names, image_names[1:], image_names[2:], strict=False):
        if all(n in rotations for n in (prev, name, nxt)):
            if turn(prev, name) > turn_deg and turn(name, nxt) > turn_deg and turn(prev, nxt) <= turn_deg:
                out.append(name)
    return out


def relocalise_contradicted(rec, db_path: Path, image_names: list[str], turn_deg: float, neighbours: int) -> list[str]:
    """Localise the ``contradicted_frames`` of the model ``rec`` again (see ``SfmOptions``) from the
    model's points their matches to nearby registered frames observe; the names of those moved."""
    by_name = {im.name: im for im in rec.images.values() if im.has_pose}
    rotations = {n: im.cam_from_world().rotation.matrix().T for n, im in by_name.items()}
    suspects = contradicted_frames(rotations, image_names, turn_deg)
    if not suspects:
        return []
    order = {n: i for i, n in enumerate(image_names)}
    db = pycolmap.Database.open(str(db_path))
    moved = []
    try:
        for name in suspects:
            image = by_name[name]
            i = order[name]
            near = [
                n
                for n in image_names[max(0, i - neighbours) : i] + image_names[i + 1 : i + 1 + neighbours]
                if n in by_name and n not in suspects
            ]
            uv, xyz, tracks = [], [], []
            for n in near:
                other = by_name[n]
                for k, kn in db.read_two_view_geometry(image.image_id, other.image_id).inlier_matches:
                    p = other.points2D[int(kn)]
                    if p.has_point3D():
                        uv.append(image.points2D[int(k)].xy)
                        xyz.append(rec.points3D[p.point3D_id].xyz)
                        tracks.append((int(k), p.point3D_id))
            need = max(MIN_RELOCALISED_INLIERS, 2 * image.num_points3D)  # twice what the old pose held
            if len(uv) < need:
                continue
            camera = rec.cameras[image.camera_id]
            found = pycolmap.estimate_and_refine_absolute_pose(np.array(uv), np.array(xyz), camera)
            if found is None or found["num_inliers"] < need:
                continue
            # the old pose's observations go (a point seen twice goes with them); the new inliers come
            for k, p in enumerate(image.points2D):
                if p.has_point3D():
                    rec.delete_observation(image.image_id, k)
            rec.frames[image.frame_id].set_cam_from_world(image.camera_id, found["cam_from_world"])
            used_keypoints, used_points = set(), set()
            for (k, pid), ok in zip(tracks, found["inlier_mask"], strict=True):
                if ok and k not in used_keypoints and pid not in used_points and rec.exists_point3D(pid):
                    rec.add_observation(pid, pycolmap.TrackElement(image.image_id, k))
                    used_keypoints.add(k)
                    used_points.add(pid)
            moved.append(name)
    finally:
        db.close()
    return moved


def adjust_after_relocalising(rec, refine_intrinsics: bool) -> None:
    """A global bundle adjustment of ``rec`` (poses, points and, with ``refine_intrinsics``, the
    focal length and distortion): the mapper's last ones ran while a relocalised frame was wrong."""
    ba = pycolmap.BundleAdjustmentOptions()
    ba.refine_focal_length = ba.refine_extra_params = refine_intrinsics
    pycolmap.bundle_adjustment(rec, ba)


def loop_pairs(names: list[str], every: int, overlap: int, per_frame: float = 2.0) -> list[tuple[str, str]]:
    """Keyframe pairs beyond the sequential window (the window's pairs are matched already): every
    ``every``-th frame a keyframe, spaced further where that would give over ``per_frame`` × frames pairs."""
    if every <= 0:
        return []
    budget = per_frame * len(names)
    while True:
        keys = list(range(0, len(names), every))
        pairs = [(names[i], names[j]) for a, i in enumerate(keys) for j in keys[a + 1 :] if j - i > overlap]
        if len(pairs) <= budget:
            return pairs
        every += 1


def _result(models: dict, image_names: list[str], seconds: dict[str, float]) -> SfmResult:
    if not models:
        return SfmResult(image_names, {}, {}, np.zeros((0, 3)), np.zeros((0, 3), np.uint8), float("nan"), 0.0, seconds)
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    poses, seen = {}, {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        seen[image.name] = int(image.num_points3D)
        cfw = image.cam_from_world()
        q_xyzw = np.asarray(cfw.rotation.quat)  # Eigen order: x, y, z, w
        q_wxyz = q_xyzw[[3, 0, 1, 2]]
        poses[image.name] = camera_to_world_from_colmap(q_wxyz, np.asarray(cfw.translation))
    pts = rec.points3D
    xyz = np.array([p.xyz for p in pts.values()]).reshape(-1, 3)
    rgb = np.array([p.color for p in pts.values()], dtype=np.uint8).reshape(-1, 3)
    tracks = [p.track.length() for p in pts.values()]
    cam = next(iter(rec.cameras.values()))
    return SfmResult(
        image_names=image_names,
        poses=poses,
        camera={
            "model": cam.model.name,
            "width": cam.width,
            "height": cam.height,
            "params": list(map(float, cam.params)),
        },
        points=xyz,
        colors=rgb,
        mean_reprojection_error=float(rec.compute_mean_reprojection_error()),
        mean_track_length=float(np.mean(tracks)) if tracks else 0.0,
        seconds=seconds,
        points_seen=seen,
    )
