"""Fingertip labels on demo frames: their pixel space, COCO conversion, predictions and the
choice of frames to label next. Shared by the API and the training job; no torch here.

Label coordinates are pixels of the demo's **full-resolution** sampled frames
(``frames/full/NNNNNN.jpg``, upright as the phone showed them), pixel centres at integers. The
detector runs on the 240×240 copies (``frames/small``), squashed without cropping, so a point maps
to the detector's frame by ``u_small = (u + 0.5) · 240 / width − 0.5`` (and likewise for v).
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from core.coco import FINGER_TRAIN_DEFAULTS, MIN_TRAIN_LABELS
from core.frames import from_small
from server.demo_frames import demo_frames, frame_size, frames_version, labellable_demos
from server.models import Demo, FingerLabel, FingerModel, User
from server.registry import finger_model_prefix, newest_accepted_finger_model
from server.storage import BlobNotFound, BlobStore, StorageError, derived_key

GOAL = 155  # the paper's labelled set
VISIBILITIES = ("visible", "occluded", "out_of_frame")


# ---- COCO --------------------------------------------------------------------------------------


def coco_file_name(demo_id: int, name: str) -> str:
    return f"demos/{demo_id}/frames/full/{name}"


def export_coco(db: Session, store: BlobStore, labels: list[FingerLabel]) -> dict:
    """COCO keypoints with DemoAT's extras: ``images[].demo_id`` and ``frame`` say which frame."""
    from core import coco

    images, annotations = [], []
    frames: dict[int, list[dict] | None] = {}
    for i, lab in enumerate(labels, start=1):
        if lab.demo_id not in frames:
            frames[lab.demo_id] = demo_frames(store, lab.demo_id, frames_version(db, lab.demo_id))
        rows = frames[lab.demo_id] or []
        name = rows[lab.frame]["name"] if lab.frame < len(rows) else f"frame{lab.frame:06d}.jpg"
        w, h = frame_size(lab.demo)
        one = coco.to_coco(
            [
                coco.FingerLabel(
                    coco_file_name(lab.demo_id, name),
                    w,
                    h,
                    [(t["u"], t["v"], t["visibility"]) for t in lab.tips],
                    lab.gripper,
                    labeller=lab.labelled_by.username if lab.labelled_by else "",
                    labelled_at=lab.updated_at.astimezone(UTC).isoformat().replace("+00:00", "Z"),
                )
            ]
        )
        image, ann = one["images"][0], one["annotations"][0]
        image.update(id=i, demo_id=lab.demo_id, frame=lab.frame)
        ann.update(id=i, image_id=i)
        ann["attributes"]["source"] = lab.source
        images.append(image)
        annotations.append(ann)
    return {
        "info": {
            "description": "DemoAT fingertip labels",
            "version": "1",
            "date_created": datetime.now(UTC).isoformat(),
            "coordinates": "pixels of the full-resolution frames; images[].demo_id and frame "
            "name the frame (index into the demo's frames.json)",
        },
        "images": images,
        "annotations": annotations,
        "categories": [coco.CATEGORY],
    }


class LabelError(ValueError):
    """A label or COCO file that cannot be stored; the message says which one and why."""


@dataclass
class ParsedLabel:
    demo_id: int
    frame: int
    tips: list[dict]
    gripper: int | None
    labeller: str
    labelled_at: datetime | None


def _parse_when(s: str) -> datetime | None:
    if not s:
        return None
    try:
        t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def _locate(image: dict) -> tuple[int, int | None, str | None]:
    """(demo_id, frame index or None, frame file name or None) of a COCO image."""
    if "demo_id" in image:
        return int(image["demo_id"]), (int(image["frame"]) if "frame" in image else None), None
    parts = str(image.get("file_name", "")).split("/")
    if len(parts) >= 3 and parts[0] == "demos" and parts[1].isdigit():
        return int(parts[1]), None, parts[-1]
    raise LabelError(
        f"image {image.get('id')}: cannot tell which demo frame it is; give demo_id and frame, "
        "or a file_name like demos/<id>/frames/full/<name>.jpg"
    )


def parse_coco(db: Session, store: BlobStore, data: Any) -> list[ParsedLabel]:
    """Check a COCO keypoints document against the demos it names; raise LabelError on the first problem."""
    if (
        not isinstance(data, dict)
        or not isinstance(data.get("images"), list)
        or not isinstance(data.get("annotations"), list)
    ):
        raise LabelError("not a COCO keypoints file: it needs 'images' and 'annotations' lists")
    images = {}
    for im in data["images"]:
        if not isinstance(im, dict) or "id" not in im:
            raise LabelError("every image needs an 'id'")
        images[im["id"]] = im
    out, seen = [], set()
    demos: dict[int, Demo | None] = {}
    for a in data["annotations"]:
        if not isinstance(a, dict):
            raise LabelError("every annotation must be an object")
        if a.get("category_id", 1) != 1:
            continue
        aid = a.get("id")
        im = images.get(a.get("image_id"))
        if im is None:
            raise LabelError(f"annotation {aid}: no image with id {a.get('image_id')}")
        demo_id, frame, name = _locate(im)
        if demo_id not in demos:
            demos[demo_id] = db.get(Demo, demo_id)
        demo = demos[demo_id]
        if demo is None:
            raise LabelError(f"annotation {aid}: no demo {demo_id}")
        rows = demo_frames(store, demo_id, frames_version(db, demo_id))
        if rows is None:
            raise LabelError(f"annotation {aid}: demo {demo_id} has no frames yet")
        if frame is None:
            frame = next((i for i, r in enumerate(rows) if r["name"] == name), None)
            if frame is None:
                raise LabelError(f"annotation {aid}: demo {demo_id} has no frame {name!r}")
        if not 0 <= frame < len(rows):
            raise LabelError(f"annotation {aid}: demo {demo_id} has frames 0–{len(rows) - 1}, not {frame}")
        k = a.get("keypoints")
        if not isinstance(k, list) or len(k) != 6 or not all(isinstance(x, int | float) for x in k):
            raise LabelError(f"annotation {aid}: keypoints must be 6 numbers (left_tip, right_tip as x, y, v)")
        if k[2] not in (0, 1, 2) or k[5] not in (0, 1, 2):
            raise LabelError(f"annotation {aid}: keypoint visibility must be 0, 1 or 2")
        w, h = frame_size(demo)
        iw, ih = int(im.get("width") or w), int(im.get("height") or h)
        sx, sy = (w / iw, h / ih) if iw and ih and w and h else (1.0, 1.0)
        vis_name = {2: "visible", 1: "occluded", 0: "out_of_frame"}
        tips = []
        for j in (0, 3):
            u, v = (k[j] + 0.5) * sx - 0.5, (k[j + 1] + 0.5) * sy - 0.5  # another tool's frame size
            tips.append({"u": round(float(u), 3), "v": round(float(v), 3), "visibility": vis_name[int(k[j + 2])]})
        check_tips(tips, (w, h))
        attrs = a.get("attributes") or {}
        g = attrs.get("gripper")
        if g not in (None, 0, 1):
            raise LabelError(f"annotation {aid}: attributes.gripper must be 0 (open), 1 (closed) or null")
        if (demo_id, frame) in seen:
            raise LabelError(f"annotation {aid}: demo {demo_id} frame {frame} is labelled twice in the file")
        seen.add((demo_id, frame))
        out.append(
            ParsedLabel(
                demo_id,
                frame,
                tips,
                g,
                str(attrs.get("labeller") or ""),
                _parse_when(str(attrs.get("labelled_at") or "")),
            )
        )
    return out


def check_tips(tips: list[dict], size: tuple[int, int]) -> None:
    """Visible and occluded tips lie inside the frame (half a pixel of slack at the borders)."""
    w, h = size
    for name, t in zip(("left", "right"), tips, strict=True):
        if (
            t["visibility"] != "out_of_frame"
            and w
            and h
            and not (-0.5 <= t["u"] <= w - 0.5 and -0.5 <= t["v"] <= h - 0.5)
        ):
            raise LabelError(
                f"the {name} tip ({t['u']:.1f}, {t['v']:.1f}) is outside the {w}×{h} frame; "
                "mark it out_of_frame instead"
            )


def labeller_ids(db: Session, names: set[str]) -> dict[str, int]:
    if not names:
        return {}
    return {u.username: u.id for u in db.execute(select(User).where(User.username.in_(names))).scalars()}


# ---- predictions and what to label next ----------------------------------------------------------

_PREDICTIONS: OrderedDict[int, dict] = OrderedDict()


def model_predictions(store: BlobStore, model: FingerModel) -> dict:
    """A model's predictions on the frames known when it was trained: ``{demo_id: {frame: {...}}}``
    with tips in full-resolution pixels and ``confidence`` in [0, 1]."""
    if model.version in _PREDICTIONS:
        return _PREDICTIONS[model.version]
    try:
        raw = json.loads(store.read_bytes(f"{finger_model_prefix(model.version)}/predictions.json"))
    except (BlobNotFound, StorageError, FileNotFoundError):
        raw = {"demos": {}}
    preds = {int(d): {int(p["frame"]): p for p in rows} for d, rows in raw["demos"].items()}
    _PREDICTIONS[model.version] = preds
    while len(_PREDICTIONS) > 4:
        _PREDICTIONS.popitem(last=False)
    return preds


def pipeline_predictions(store: BlobStore, demo: Demo) -> dict[int, dict]:
    """The fingers stage's output for a demo (gripper.json, 240×240 pixels) in label form."""
    try:
        grip = json.loads(store.read_bytes(derived_key(demo.id, "gripper.json")))
    except (BlobNotFound, StorageError, FileNotFoundError):
        return {}
    size = frame_size(demo)
    source = str(grip.get("source") or "")
    version = int(source.rsplit("v", 1)[1]) if source.startswith("finger model v") else None
    out = {}
    for i, f in enumerate(grip.get("frames") or []):
        tips = [from_small(u, v, size) for u, v in f["tips"]]
        out[i] = {
            "frame": i,
            "tips": [[round(u, 2), round(v, 2)] for u, v in tips],
            "confidence": float(f["confidence"]),
            "state": int(f["state"]),
            "version": version,
        }
    return out


def prediction_for_label(p: dict, model_version: int | None) -> dict:
    return {
        "tips": [{"u": u, "v": v, "visibility": "visible"} for u, v in p["tips"]],
        "gripper": int(p["state"]),
        "confidence": round(float(p["confidence"]), 4),
        "model_version": p.get("version", model_version),
    }  # the pipeline may have used an older one


def next_frames(
    db: Session,
    store: BlobStore,
    limit: int = 10,
    demo_id: int | None = None,
    exclude: set[tuple[int, int]] | None = None,
) -> dict:
    """Frames to label next.

    With an accepted detector: its least confident unlabelled frames first (a frame's confidence is
    the lower of its two tips' heatmap peaks), prediction included for correction. Without one, a
    spread: round robin over scenes, then over their demos (fewest labels first), each pick the
    frame farthest in time from that demo's labelled and picked frames; where the pipeline already
    predicted states, the gripper state the labelled set has fewer of is preferred.
    """
    exclude = exclude or set()
    demos = [(d, v) for d, v in labellable_demos(db) if demo_id is None or d.id == demo_id]
    labelled: dict[int, set[int]] = {}
    for d_id, fr in db.execute(select(FingerLabel.demo_id, FingerLabel.frame)):
        labelled.setdefault(d_id, set()).add(fr)
    counts = _gripper_counts(db)
    model = newest_accepted_finger_model(db)
    model_preds = model_predictions(store, model) if model else {}
    pool = []  # (demo, frames, predictions)
    for demo, version in demos:
        rows = demo_frames(store, demo.id, version)
        if not rows:
            continue
        preds = model_preds.get(demo.id) or {}
        if model and not preds:
            preds = pipeline_predictions(store, demo)  # processed after the model was trained
        pool.append((demo, rows, preds))
    items: list[dict] = []
    taken: dict[int, set[int]] = {d.id: set(labelled.get(d.id, set())) for d, _r, _p in pool}
    for d_id, fr in exclude:
        taken.setdefault(d_id, set()).add(fr)

    def item(demo: Demo, rows: list[dict], i: int, pred: dict | None, reason: str) -> dict:
        w, h = frame_size(demo)
        return {
            "demo_id": demo.id,
            "frame": i,
            "name": rows[i]["name"],
            "stamp": rows[i]["stamp"],
            "frames": len(rows),
            "scene": demo.scene,
            "task": demo.task.value,
            "width": w,
            "height": h,
            "prediction": prediction_for_label(pred, model.version if model else None) if pred else None,
            "reason": reason,
        }

    if model and any(p for _d, _r, p in pool):
        cands = []
        for demo, rows, preds in pool:
            for i, p in preds.items():
                if i < len(rows) and i not in taken[demo.id]:
                    cands.append((float(p["confidence"]), demo.id, i, demo, rows, p))
        cands.sort(key=lambda c: (c[0], c[1], c[2]))
        picked: dict[int, list[int]] = {}
        for conf, d_id, i, demo, rows, p in cands:
            if len(items) >= limit:
                break
            if any(abs(i - j) <= 2 for j in picked.get(d_id, ())):
                continue  # two doubtful neighbours in one batch: one of them teaches nearly as much
            picked.setdefault(d_id, []).append(i)
            items.append(item(demo, rows, i, p, f"least confident ({conf:.2f})"))
        return {"items": items, "model_version": model.version}

    by_scene: dict[str, list] = {}
    for entry in sorted(pool, key=lambda e: (len(labelled.get(e[0].id, ())), e[0].id)):
        by_scene.setdefault(entry[0].scene or "", []).append(entry)
    scenes = sorted(by_scene, key=lambda s: sum(len(labelled.get(e[0].id, ())) for e in by_scene[s]))
    want = 1 if counts.get(1, 0) < counts.get(0, 0) else 0  # the state the labelled set lacks
    pointer = {s: 0 for s in scenes}
    stalled = 0
    while len(items) < limit and scenes and stalled < len(scenes):
        stalled = 0
        for s in list(scenes):
            if len(items) >= limit:
                break
            entries = by_scene[s]
            for _ in range(len(entries)):
                demo, rows, preds = entries[pointer[s] % len(entries)]
                pointer[s] += 1
                i = _farthest(len(rows), taken[demo.id], preds, want)
                if i is None:
                    continue
                taken[demo.id].add(i)
                pred = preds.get(i)
                items.append(item(demo, rows, i, pred, "spread over demos and scenes"))
                if pred is not None:
                    want = 1 - int(pred["state"])
                break
            else:
                stalled += 1
    return {"items": items, "model_version": None}


def _farthest(n: int, taken: set[int], preds: dict[int, dict], want: int) -> int | None:
    free = [i for i in range(n) if i not in taken]
    if not free:
        return None
    if preds:
        matching = [i for i in free if i in preds and int(preds[i]["state"]) == want]
        free = matching or free
    if not taken:
        return free[len(free) // 2]
    t = sorted(taken)
    import bisect

    def gap(i: int) -> int:
        k = bisect.bisect_left(t, i)
        return min(abs(i - t[j]) for j in (k - 1, k) if 0 <= j < len(t))

    return max(free, key=lambda i: (gap(i), -i))


def _gripper_counts(db: Session) -> dict[int | None, int]:
    from sqlalchemy import func

    return {g: n for g, n in db.execute(select(FingerLabel.gripper, func.count()).group_by(FingerLabel.gripper))}


def summary(db: Session) -> dict:
    from sqlalchemy import func

    counts = _gripper_counts(db)
    total = sum(counts.values())
    per_demo = db.execute(select(FingerLabel.demo_id, func.count()).group_by(FingerLabel.demo_id)).all()
    by_user = db.execute(
        select(User.username, func.count())
        .select_from(FingerLabel)
        .join(User, User.id == FingerLabel.labelled_by_id)
        .group_by(User.username)
    ).all()
    scenes = db.execute(
        select(func.count(func.distinct(Demo.scene)))
        .select_from(FingerLabel)
        .join(Demo, FingerLabel.demo_id == Demo.id)
    ).scalar()
    model = newest_accepted_finger_model(db)
    return {
        "total": total,
        "goal": GOAL,
        "remaining": max(0, GOAL - total),
        "closed": counts.get(1, 0),
        "open": counts.get(0, 0),
        "gripper_unknown": counts.get(None, 0),
        "demos": len(per_demo),
        "scenes": scenes or 0,
        "by_labeller": {u: n for u, n in by_user},
        "model_version": model.version if model else None,
    }


# ---- training jobs -------------------------------------------------------------------------------


class TrainParamsError(ValueError):
    pass


def train_params(db: Session, params: dict) -> dict:
    """Checked parameters of a ``train_fingers`` job, defaults filled in; and enough labels to train."""
    unknown = set(params) - set(FINGER_TRAIN_DEFAULTS)
    if unknown:
        raise TrainParamsError(
            f"Unknown train_fingers params: {', '.join(sorted(unknown))}; known: {', '.join(FINGER_TRAIN_DEFAULTS)}"
        )
    out = {**FINGER_TRAIN_DEFAULTS, **params}
    limits = {"steps": (10, 20000), "batch": (1, 64), "seed": (0, 2**31 - 1)}
    for k, (lo, hi) in limits.items():
        if not isinstance(out[k], int) or isinstance(out[k], bool) or not lo <= out[k] <= hi:
            raise TrainParamsError(f"{k} must be a whole number from {lo} to {hi}")
    if not isinstance(out["holdout"], int | float) or not 0.0 <= out["holdout"] <= 0.5:
        raise TrainParamsError("holdout must be a fraction from 0 to 0.5 (labelled frames kept for evaluation)")
    counts = _gripper_counts(db)
    total = sum(counts.values())
    if total < MIN_TRAIN_LABELS or not counts.get(0) or not counts.get(1):
        raise TrainParamsError(
            f"Training needs at least {MIN_TRAIN_LABELS} labelled frames including both gripper states; "
            f"there are {total} ({counts.get(1, 0)} closed, {counts.get(0, 0)} open)"
        )
    return out
