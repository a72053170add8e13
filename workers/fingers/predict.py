"""Gripper labels for every frame of a video or image folder (on their small-frame copies): ``gripper.csv``."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from core.frames import SMALL
from workers.fingers.detector import predict_array
from workers.fingers.gripper import states
from workers.video import frame_source


def predict_source(
    ckpt: dict, source: Path, progress: Callable[[float, str], None] | None = None, batch: int = 64
) -> list[dict]:
    """Per frame: stamp, state (1 closed), confidence, both fingertips in the frame's pixels."""
    rows, buf, meta = [], [], []

    def flush() -> None:
        pred = predict_array(ckpt, np.stack(buf))
        for (idx, stamp, sx, sy), tips, conf, dist in zip(
            meta, pred["tips"], pred["confidence"], pred["distance"], strict=True
        ):
            rows.append(
                {
                    "index": idx,
                    "stamp": stamp,
                    "distance_px": float(dist),
                    "confidence": float(conf.min()),
                    "tips": [((u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5) for u, v in tips],
                }
            )
        buf.clear()
        meta.clear()
        if progress:
            progress(0.0, f"{len(rows)} frames")

    for idx, stamp, img in frame_source(source):
        h, w = img.shape[:2]
        buf.append(cv2.resize(np.ascontiguousarray(img), (SMALL, SMALL), interpolation=cv2.INTER_AREA))
        meta.append((idx, stamp, w / SMALL, h / SMALL))
        if len(buf) == batch:
            flush()
    if buf:
        flush()
    state, low = states(
        np.array([r["distance_px"] for r in rows]), np.array([r["confidence"] for r in rows]), ckpt["gripper"]
    )
    for r, s, lo in zip(rows, state, low, strict=True):
        r["state"], r["low_confidence"] = int(s), bool(lo)
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["stamp", "state", "confidence", "left_u", "left_v", "right_u", "right_v"])
        for r in rows:
            (lu, lv), (ru, rv) = r["tips"]
            w.writerow(
                [
                    f"{r['stamp']:.6f}",
                    r["state"],
                    f"{r['confidence']:.4f}",
                    f"{lu:.2f}",
                    f"{lv:.2f}",
                    f"{ru:.2f}",
                    f"{rv:.2f}",
                ]
            )
