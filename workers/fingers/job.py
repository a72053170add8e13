"""The ``train_fingers`` job: labels in the database → a versioned detector in the blob store.

Builds a dataset from every label (its demo's 240×240 frame from storage, the label mapped from
full-resolution pixels), holds out part of it for evaluation (whole demos when there are enough),
trains, evaluates, stores the checkpoint and its predictions on every published frame (for
model-assisted labelling), and records a ``FingerModel`` with the next version.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import sqlalchemy.exc
from sqlalchemy import func, select
from sqlalchemy.orm import selectinload

from core import coco
from core.frames import SMALL, from_small, to_small
from core.jsonable import finite
from server.db import session_scope
from server.demo_frames import demo_frames, frame_size, frames_version, labellable_demos
from server.models import FingerLabel, FingerModel, ModelStatus
from server.registry import finger_model_prefix, newest_accepted_finger_model
from server.settings import get_settings
from server.storage import derived_key, get_blob_store


def _dataset(store, folder: Path) -> tuple[list[coco.FingerLabel], list[int]]:
    """Labels as 240×240 COCO records with their frames written to ``folder``; and each one's demo."""
    folder.mkdir(parents=True, exist_ok=True)
    out, demo_of = [], []
    with session_scope() as db:
        rows = list(
            db.execute(
                select(FingerLabel)
                .options(selectinload(FingerLabel.demo), selectinload(FingerLabel.labelled_by))
                .order_by(FingerLabel.demo_id, FingerLabel.frame)
            ).scalars()
        )
        for lab in rows:
            frames = demo_frames(store, lab.demo_id, frames_version(db, lab.demo_id))
            if not frames or lab.frame >= len(frames):
                continue  # the demo was re-processed with fewer frames: the label no longer fits
            name = frames[lab.frame]["name"]
            size = frame_size(lab.demo)
            file_name = f"d{lab.demo_id}_{name}"
            (folder / file_name).write_bytes(store.read_bytes(derived_key(lab.demo_id, "frames", "small", name)))
            tips = [(*to_small(t["u"], t["v"], size), t["visibility"]) for t in lab.tips]
            out.append(
                coco.FingerLabel(
                    file_name,
                    SMALL,
                    SMALL,
                    tips,
                    lab.gripper,
                    labeller=lab.labelled_by.username if lab.labelled_by else "",
                )
            )
            demo_of.append(lab.demo_id)
    return out, demo_of


def split(labels: list[coco.FingerLabel], demo_of: list[int], holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """Indices for training and evaluation. Whole demos are held out when there are at least four
    (frames of one video look alike, so that is the honest measure); otherwise random frames. The
    training side keeps both gripper states, which the threshold needs."""
    n = len(labels)
    if holdout <= 0 or n < 10:
        return list(range(n)), []
    rng = np.random.default_rng(seed)
    demos = sorted(set(demo_of))
    test: set[int] = set()
    if len(demos) >= 4:
        for d in rng.permutation(demos):
            if len(test) >= holdout * n:
                break
            test |= {i for i in range(n) if demo_of[i] == d}
    else:
        test = set(rng.permutation(n)[: int(round(holdout * n))].tolist())
    train = [i for i in range(n) if i not in test]
    if {labels[i].gripper for i in train} >= {0, 1} and len(train) >= coco.MIN_TRAIN_LABELS:
        return train, sorted(test)
    test = set(rng.permutation(n)[: int(round(holdout * n))].tolist())  # random frames, then
    return [i for i in range(n) if i not in test], sorted(test)


def _predict_all(ckpt: dict, store, reporter=None) -> dict:
    """The new detector on every published frame, for model-assisted labelling."""
    import cv2

    from workers.fingers.detector import predict_array

    out: dict[str, list[dict]] = {}
    with session_scope() as db:
        demos = [(d.id, frame_size(d), v) for d, v in labellable_demos(db)]
    for k, (demo_id, size, version) in enumerate(demos):
        frames = demo_frames(store, demo_id, version) or []
        imgs = []
        for r in frames:
            buf = np.frombuffer(store.read_bytes(derived_key(demo_id, "frames", "small", r["name"])), np.uint8)
            imgs.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
        if not imgs:
            continue
        pred = predict_array(ckpt, np.stack(imgs))
        from workers.fingers.gripper import states

        state, _low = states(pred["distance"], pred["confidence"].min(axis=1), ckpt["gripper"])
        rows = []
        for i, (tips, conf, s) in enumerate(zip(pred["tips"], pred["confidence"], state, strict=True)):
            full = [from_small(float(u), float(v), size) for u, v in tips]
            rows.append(
                {
                    "frame": i,
                    "tips": [[round(u, 2), round(v, 2)] for u, v in full],
                    "confidence": round(float(conf.min()), 4),
                    "state": int(s),
                }
            )
        out[str(demo_id)] = rows
        if reporter:
            reporter.progress(0.9 + 0.08 * (k + 1) / max(1, len(demos)), f"predicted {k + 1}/{len(demos)} demos")
    return out


def run(params: dict, reporter) -> dict:
    import torch

    from workers.fingers.train import evaluate, train

    settings = get_settings()
    store = get_blob_store(settings.storage_dir)
    params = {**coco.FINGER_TRAIN_DEFAULTS, **params}
    work = settings.work_dir / "finger-training" / f"job{reporter.job_id}"
    shutil.rmtree(work, ignore_errors=True)
    try:
        reporter.progress(0.0, "collecting labelled frames")
        labels, demo_of = _dataset(store, work / "frames")
        if {lab.gripper for lab in labels} < {0, 1} or len(labels) < coco.MIN_TRAIN_LABELS:
            raise ValueError(
                f"Training needs at least {coco.MIN_TRAIN_LABELS} labelled frames including both "
                f"gripper states; found {len(labels)}"
            )
        tr, te = split(labels, demo_of, float(params["holdout"]), int(params["seed"]))
        train_labels, test_labels = [labels[i] for i in tr], [labels[i] for i in te]
        reporter.log(f"{len(train_labels)} frames to train on, {len(test_labels)} held out ({len(set(demo_of))} demos)")

        def progress(f: float, msg: str) -> None:
            reporter.progress(0.05 + 0.8 * f, msg)

        ckpt = train(
            train_labels,
            work / "frames",
            steps=int(params["steps"]),
            batch=int(params["batch"]),
            seed=int(params["seed"]),
            threads=max(1, min(torch.get_num_threads(), 4)),
            progress=progress,
        )
        reporter.progress(0.86, "evaluating")
        metrics = {"train": evaluate(ckpt, train_labels, work / "frames")}
        if test_labels:
            metrics["held_out"] = evaluate(ckpt, test_labels, work / "frames")
        metrics.update(
            threshold_px=ckpt["gripper"]["threshold_px"],
            seconds=round(ckpt["seconds"], 1),
            steps=int(params["steps"]),
            held_out_demos=sorted({demo_of[i] for i in te}),
        )
        metrics = finite(metrics)
        ckpt["metrics"] = metrics
        predictions = _predict_all(ckpt, store, reporter)
        version = _record(ckpt, predictions, metrics, len(labels), reporter.job_id, store)
        reporter.log(f"finger model v{version}: " + json.dumps(metrics.get("held_out", metrics["train"])))
        return {"version": version, "metrics": metrics, "n_labels": len(labels)}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _record(ckpt: dict, predictions: dict, metrics: dict, n_labels: int, job_id: int, store) -> int:
    """Store the weights under the next free version and record it (two jobs may race: retry)."""
    import torch

    for _ in range(10):
        with session_scope() as db:
            version = (db.scalar(select(func.max(FingerModel.version))) or 0) + 1
        prefix = finger_model_prefix(version)
        buf = io.BytesIO()
        ckpt["version"] = version
        torch.save(ckpt, buf)
        store.put(f"{prefix}/model.pt", buf.getvalue())
        store.put(f"{prefix}/predictions.json", json.dumps({"version": version, "demos": predictions}).encode())
        try:
            with session_scope() as db:
                db.add(
                    FingerModel(
                        version=version,
                        status=ModelStatus.trained,
                        key=f"{prefix}/model.pt",
                        metrics=metrics,
                        n_labels=n_labels,
                        job_id=job_id,
                    )
                )
            return version
        except sqlalchemy.exc.IntegrityError:
            continue
    raise RuntimeError("could not claim a finger model version after 10 tries")


def model_for_pipeline() -> tuple[Path | None, str | None]:
    """The newest accepted model as a local file (cached by version), else ``DEMOAT_FINGER_MODEL``."""
    settings = get_settings()
    with session_scope() as db:
        m = newest_accepted_finger_model(db)
        version, key = (m.version, m.key) if m else (None, None)
    if version is None:
        return settings.finger_model, (str(settings.finger_model) if settings.finger_model else None)
    local = settings.work_dir / "finger-models" / f"v{version}.pt"
    if not local.exists():
        local.parent.mkdir(parents=True, exist_ok=True)
        tmp = local.with_suffix(".tmp")
        tmp.write_bytes(get_blob_store(settings.storage_dir).read_bytes(key))
        tmp.replace(local)
    return local, f"finger model v{version}"
