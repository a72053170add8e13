"""Pipeline stages over a workspace folder. Each reads its inputs from earlier stages' files and
writes its own, so a stage can be re-run alone; none modifies the original.

Workspace layout::

    input video (any name) or images/   the original, read only
    probe.json                          container, codec, fps, size, rotation
    frames.json, frames/full/*.jpg      sampled frames at full resolution
    frames/small/*.jpg                  240×240 copies for training
    reconstruction.json, points.npz     poses of registered frames, sparse points, camera
    gripper.json                        per-frame gripper state (finger stage)
    trajectory.txt, actions.csv         TUM trajectory and per-step actions
    quality.json                        metrics and flags
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.frames import SMALL
from core.geometry import scale_intrinsics
from workers.pipeline.options import PipelineOptions
from workers.video import image_names

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class StageInputs:
    """What a demo brings besides its workspace: the original, and its device's calibration and mask."""

    video: Path | None = None  # the original video, or
    images: Path | None = None  # a folder of images in sorted file-name order
    mask: Path | None = None  # static tool mask for this device (black = tool)
    intrinsics: list[float] | None = None  # PINHOLE fx fy cx cy when the device is calibrated
    distortion: list[float] | None = None  # OpenCV's k1 k2 p1 p2 [k3] with them, when calibrated from a video
    intrinsics_size: tuple[int, int] | None = None  # the frame size the intrinsics were measured at
    finger_model: Path | None = None  # the fingertip detector, if one has been trained
    finger_model_name: str | None = None  # how gripper.json names the detector (e.g. "finger model v3")


@dataclass
class StageContext:
    """A stage's workspace folder, its inputs, the pipeline's options, and where progress goes."""

    workspace: Path
    inputs: StageInputs
    options: PipelineOptions = field(default_factory=PipelineOptions)
    progress: Progress = field(default=lambda _f, _m: None)

    def path(self, *parts: str) -> Path:
        return self.workspace.joinpath(*parts)

    def read_json(self, name: str):
        return json.loads(self.path(name).read_text())

    def write_json(self, name: str, data) -> None:
        tmp = self.path(name + ".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(self.path(name))


def probe(ctx: StageContext) -> dict:
    from core.video import probe as probe_video

    if ctx.inputs.video is not None:
        info = probe_video(ctx.inputs.video, decode_one=True).to_json()
    else:
        names = image_names(ctx.inputs.images)
        if not names:
            raise ValueError(f"no images in {ctx.inputs.images}")
        import cv2

        h, w = cv2.imread(str(ctx.inputs.images / names[0])).shape[:2]
        info = {
            "container": "images",
            "codec": "images",
            "width": w,
            "height": h,
            "fps": 0.0,
            "duration_s": 0.0,
            "frames": len(names),
            "rotation": 0,
        }
    ctx.write_json("probe.json", info)
    return {"video": info}


def frames(ctx: StageContext) -> dict:
    """Sample frames: full resolution for reconstruction, 240×240 for training."""
    import cv2

    from core.video import frames as decode
    from workers.quality import image_stats

    full, small = ctx.path("frames", "full"), ctx.path("frames", "small")
    for d in (full, small):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    info = ctx.read_json("probe.json")
    rows = []
    if ctx.inputs.video is not None:
        every = max(1, int(round((info["fps"] or 30) / ctx.options.frames_fps)))
        total = info.get("frames") or 0
        source = ((i, stamp, img) for i, stamp, img in decode(ctx.inputs.video, every))
    else:
        every, names = 1, image_names(ctx.inputs.images)
        total = len(names)
        source = ((i, float(i), cv2.imread(str(ctx.inputs.images / n))[..., ::-1]) for i, n in enumerate(names))
    rot = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}.get(info["rotation"])
    for i, stamp, img in source:
        if rot is not None:
            img = cv2.rotate(img, rot)  # upright, as the phone showed it
        name = f"{i:06d}.jpg"
        bgr = np.ascontiguousarray(img[..., ::-1])
        cv2.imwrite(str(full / name), bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imwrite(
            str(small / name),
            cv2.resize(bgr, (SMALL, SMALL), interpolation=cv2.INTER_AREA),
            [cv2.IMWRITE_JPEG_QUALITY, 92],
        )
        rows.append({"name": name, "index": i, "stamp": round(stamp, 6), **image_stats(img[::2, ::2])})
        if total:
            ctx.progress(min(1.0, i / total), f"frame {i}/{total}")
    if len(rows) < 3:
        raise ValueError(f"only {len(rows)} frames could be sampled; the video is too short")
    ctx.write_json("frames.json", {"every": every, "source_fps": info["fps"], "frames": rows})
    return {"sampled": len(rows), "every": every}


def reconstruct(ctx: StageContext) -> dict:
    from workers.sfm import SfmOptions
    from workers.sfm import reconstruct as run_sfm

    rows = ctx.read_json("frames.json")["frames"]
    names = [r["name"] for r in rows]
    opts = SfmOptions(
        mapper=ctx.options.mapper,
        mask_path=_mask_for(ctx),
        max_num_features=ctx.options.max_num_features,
        first_octave=-1 if ctx.options.upsample else 0,
        num_threads=ctx.options.threads,
    )
    if ctx.inputs.intrinsics is not None:
        # A calibration from the printed board is held fixed: its corners, seen at many tilts and
        # depths, pin the focal length down far better than a short demo's mostly forward motion,
        # which is where self-calibration goes wrong (docs/pipeline.md, "Device calibration").
        opts.camera_model, opts.camera_params = camera_model(_scaled_intrinsics(ctx), ctx.inputs.distortion)
        opts.refine_intrinsics = False
    result = run_sfm(ctx.path("frames", "full"), names, ctx.path("sfm"), opts, progress=lambda f, m: ctx.progress(f, m))
    if len(result.poses) < 2:
        raise ValueError(
            f"fewer than two frames were reconstructed ({len(result.poses)} of {len(names)}): "
            "too little texture, motion or overlap"
        )
    poses = {n: {"R": R.tolist(), "c": c.tolist()} for n, (R, c) in result.poses.items()}
    ctx.write_json(
        "reconstruction.json",
        {
            "names": names,
            "poses": poses,
            "camera": result.camera,
            "reprojection_px": result.mean_reprojection_error,
            "track_length": result.mean_track_length,
            "points_seen": result.points_seen,
            "seconds": result.seconds,
            "mapper": ctx.options.mapper,
            "upsample": ctx.options.upsample,
        },
    )
    keep = np.random.default_rng(0).permutation(len(result.points))[:20000]  # light enough for a browser
    np.savez_compressed(ctx.path("points.npz"), xyz=result.points[keep].astype(np.float32), rgb=result.colors[keep])
    shutil.rmtree(ctx.path("sfm"), ignore_errors=True)  # the database is large and rebuilt on a re-run
    return {"registered": len(poses), "frames": len(names), "reprojection_px": result.mean_reprojection_error}


def _mask_for(ctx: StageContext) -> Path | None:
    """The device mask resized to the frames (COLMAP wants one mask per camera, same size)."""
    if ctx.inputs.mask is None:
        return None
    import cv2

    first = next(iter(sorted(ctx.path("frames", "full").iterdir())))
    h, w = cv2.imread(str(first)).shape[:2]
    m = cv2.imread(str(ctx.inputs.mask), cv2.IMREAD_GRAYSCALE)
    if m.shape != (h, w):
        m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
    out = ctx.path("mask.png")
    cv2.imwrite(str(out), np.where(m > 127, 255, 0).astype(np.uint8))
    return out


def camera_model(intrinsics: list[float], distortion: list[float] | None) -> tuple[str, list[float]]:
    """COLMAP's camera model and params for pinhole ``fx fy cx cy`` and OpenCV's distortion: none is
    PINHOLE, ``k1 k2 p1 p2`` OPENCV, ``k1 k2 p1 p2 k3`` FULL_OPENCV (k4…k6 zero). Distortion
    coefficients act on normalised coordinates, so they hold at any frame size."""
    if not distortion or not any(distortion):
        return "PINHOLE", list(intrinsics)
    if len(distortion) == 4:
        return "OPENCV", [*intrinsics, *distortion]
    if len(distortion) == 5:
        return "FULL_OPENCV", [*intrinsics, *distortion, 0.0, 0.0, 0.0]
    raise ValueError(f"distortion must be k1 k2 p1 p2 [k3], not {len(distortion)} numbers")


def _scaled_intrinsics(ctx: StageContext) -> list[float]:
    if ctx.inputs.intrinsics_size is None:
        return list(ctx.inputs.intrinsics)
    info = ctx.read_json("probe.json")
    return scale_intrinsics(ctx.inputs.intrinsics, ctx.inputs.intrinsics_size, (info["width"], info["height"]))


def fingers(ctx: StageContext) -> dict:
    """Gripper state per sampled frame from the fingertip detector (on the 240×240 frames).
    Without a trained detector the stage records that there are none and is skipped."""
    if ctx.inputs.finger_model is None or not Path(ctx.inputs.finger_model).exists():
        ctx.write_json("gripper.json", {"source": None, "frames": []})
        return {"skipped": "no finger detector has been trained yet"}
    from workers.fingers.detector import load
    from workers.fingers.predict import predict_source

    rows = predict_source(
        load(ctx.inputs.finger_model), ctx.path("frames", "small"), progress=lambda f, m: ctx.progress(f, m)
    )
    names = [r["name"] for r in ctx.read_json("frames.json")["frames"]]
    frames_out = [
        {
            "name": n,
            "state": r["state"],
            "confidence": round(r["confidence"], 4),
            "low_confidence": r["low_confidence"],
            "tips": [[round(u, 2), round(v, 2)] for u, v in r["tips"]],
        }
        for n, r in zip(names, rows, strict=True)
    ]
    source = ctx.inputs.finger_model_name or str(ctx.inputs.finger_model)
    ctx.write_json("gripper.json", {"source": source, "frames": frames_out})
    return {
        "closed": sum(f["state"] for f in frames_out),
        "low_confidence": sum(f["low_confidence"] for f in frames_out),
        "model": source,
    }


def _poses(ctx: StageContext):
    rec = ctx.read_json("reconstruction.json")
    rows = ctx.read_json("frames.json")["frames"]
    registered = [r["name"] in rec["poses"] for r in rows]
    R = [np.array(rec["poses"][r["name"]]["R"]) if ok else None for r, ok in zip(rows, registered, strict=True)]
    c = [np.array(rec["poses"][r["name"]]["c"]) if ok else None for r, ok in zip(rows, registered, strict=True)]
    return rec, rows, registered, R, c


def actions(ctx: StageContext) -> dict:
    from workers.trajectory import segments, write_actions, write_trajectory

    _rec, rows, registered, R, c = _poses(ctx)
    if sum(registered) < 2:
        raise ValueError("fewer than two frames were reconstructed: no trajectory to make actions from")
    stamps = [r["stamp"] for r in rows]
    segs = segments(registered, R, c)
    grip = ctx.read_json("gripper.json") if ctx.path("gripper.json").exists() else {"frames": []}
    gripper = [f["state"] for f in grip["frames"]] if len(grip["frames"]) == len(rows) else None
    write_trajectory(ctx.path("trajectory.txt"), stamps, R, c, registered)
    write_actions(ctx.path("actions.csv"), segs, stamps, gripper)
    main = max(segs, key=lambda s: len(s.indices)) if segs else None
    return {
        "segments": len(segs),
        "steps": sum(len(s.indices) - 1 for s in segs),
        "scale": main.actions.scale if main else None,
        "segment_scales": [s.actions.scale for s in segs],
    }


def quality(ctx: StageContext) -> dict:
    from workers.quality import assess
    from workers.trajectory import segments

    rec, rows, registered, R, c = _poses(ctx)
    segs = segments(registered, R, c)
    grip = ctx.read_json("gripper.json")["frames"] if ctx.path("gripper.json").exists() else []
    report = assess(
        stamps=[r["stamp"] for r in rows],
        registered=registered,
        R=R,
        c=c,
        frame_stats=rows,
        reprojection_px=rec["reprojection_px"],
        track_length=rec["track_length"],
        points_seen=[rec["points_seen"].get(r["name"]) for r in rows] if "points_seen" in rec else None,
        source_fps=ctx.read_json("frames.json")["source_fps"],
        segments=segs,
        low_confidence=[bool(g["low_confidence"]) for g in grip],
    )
    ctx.write_json("quality.json", report)
    return report


STAGES: dict[str, Callable[[StageContext], dict]] = {
    "probe": probe,
    "frames": frames,
    "reconstruct": reconstruct,
    "fingers": fingers,
    "actions": actions,
    "quality": quality,
}
# what each stage leaves in the workspace, for the blob store
OUTPUTS: dict[str, list[str]] = {
    "probe": ["probe.json"],
    "frames": ["frames.json", "frames/full/*", "frames/small/*"],
    "reconstruct": ["reconstruction.json", "points.npz"],
    "fingers": ["gripper.json"],
    "actions": ["trajectory.txt", "actions.csv"],
    "quality": ["quality.json"],
}
