"""Finger labels as COCO keypoints, so other tools read them.

One category, ``grabber``, with keypoints ``left_tip`` and ``right_tip``; visibility ``v`` is
COCO's: 2 visible, 1 labelled but occluded, 0 out of frame. The gripper state (1 closed, 0 open)
travels as ``attributes.gripper`` on the annotation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

VIS_TO_COCO = {"visible": 2, "occluded": 1, "out_of_frame": 0}
COCO_TO_VIS = {v: k for k, v in VIS_TO_COCO.items()}
# Training a detector from these labels: the API checks a job's parameters against these and the job
# fills in what is missing (one statement of each default).
MIN_TRAIN_LABELS = 8
FINGER_TRAIN_DEFAULTS = {"steps": 800, "batch": 16, "seed": 0, "holdout": 0.2}
CATEGORY = {
    "id": 1,
    "name": "grabber",
    "supercategory": "tool",
    "keypoints": ["left_tip", "right_tip"],
    "skeleton": [[1, 2]],
}


@dataclass
class FingerLabel:
    file_name: str
    width: int
    height: int
    tips: list[tuple[float, float, str]]  # (u, v, visibility) for left, right
    gripper: int | None  # 1 closed, 0 open, None unknown
    labeller: str = ""
    labelled_at: str = ""


def to_coco(labels: list[FingerLabel]) -> dict:
    images, annotations = [], []
    for i, lab in enumerate(labels, start=1):
        images.append({"id": i, "file_name": lab.file_name, "width": lab.width, "height": lab.height})
        kps = []
        for u, v, vis in lab.tips:
            kps += [round(float(u), 3), round(float(v), 3), VIS_TO_COCO[vis]]
        xs = [kps[0], kps[3]]
        ys = [kps[1], kps[4]]
        annotations.append(
            {
                "id": i,
                "image_id": i,
                "category_id": 1,
                "keypoints": kps,
                "num_keypoints": sum(1 for k in kps[2::3] if k > 0),
                "bbox": [min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)],
                "iscrowd": 0,
                "area": 0,
                "attributes": {"gripper": lab.gripper, "labeller": lab.labeller, "labelled_at": lab.labelled_at},
            }
        )
    return {
        "info": {"description": "DemoAT fingertip labels"},
        "images": images,
        "annotations": annotations,
        "categories": [CATEGORY],
    }


def from_coco(data: dict) -> list[FingerLabel]:
    images = {im["id"]: im for im in data["images"]}
    out = []
    for a in data["annotations"]:
        if a.get("category_id") != 1:
            continue
        im = images[a["image_id"]]
        k = a["keypoints"]
        if len(k) != 6:
            raise ValueError(f"annotation {a['id']}: expected 2 keypoints, got {len(k) // 3}")
        attrs = a.get("attributes") or {}
        out.append(
            FingerLabel(
                file_name=im["file_name"],
                width=im["width"],
                height=im["height"],
                tips=[(k[0], k[1], COCO_TO_VIS[k[2]]), (k[3], k[4], COCO_TO_VIS[k[5]])],
                gripper=attrs.get("gripper"),
                labeller=attrs.get("labeller", ""),
                labelled_at=attrs.get("labelled_at", ""),
            )
        )
    return out


def write(path: Path, labels: list[FingerLabel]) -> None:
    Path(path).write_text(json.dumps(to_coco(labels), indent=1))


def read(path: Path) -> list[FingerLabel]:
    return from_coco(json.loads(Path(path).read_text()))
