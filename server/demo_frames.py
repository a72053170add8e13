"""A stored demo's sampled frames: their size, the frames stage's version, the list of frames.

Read by the API (labelling, review) and by the workers (the detector's training job): the part of
the server's data layer that both sides share.
"""

from __future__ import annotations

import json
from collections import OrderedDict

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Demo, DemoStage, StageStatus
from server.storage import BlobNotFound, BlobStore, StorageError, derived_key


def frame_size(demo: Demo) -> tuple[int, int]:
    """Width and height of the demo's full-resolution frames (rotated upright like the frames stage)."""
    v = demo.video or {}
    w, h = int(v.get("width") or 0), int(v.get("height") or 0)
    if int(v.get("rotation") or 0) in (90, 270):
        w, h = h, w
    return w, h


# frames.json per demo, keyed by the frames stage's finish time (a re-run replaces the file)
_FRAMES: OrderedDict[tuple[int, str], list[dict]] = OrderedDict()


def frames_stage_done(db: Session, demo_id: int) -> DemoStage | None:
    return db.execute(
        select(DemoStage).where(
            DemoStage.demo_id == demo_id, DemoStage.name == "frames", DemoStage.status == StageStatus.done
        )
    ).scalar_one_or_none()


def demo_frames(store: BlobStore, demo_id: int, version: str = "") -> list[dict] | None:
    """The demo's sampled frames (``name``, ``index``, ``stamp``), or None before the frames stage."""
    key = (demo_id, version)
    if key in _FRAMES:
        _FRAMES.move_to_end(key)
        return _FRAMES[key]
    try:
        rows = json.loads(store.read_bytes(derived_key(demo_id, "frames.json")))["frames"]
    except (BlobNotFound, StorageError, FileNotFoundError):
        return None
    rows = [{"name": r["name"], "index": r["index"], "stamp": r["stamp"]} for r in rows]
    _FRAMES[key] = rows
    while len(_FRAMES) > 512:
        _FRAMES.popitem(last=False)
    return rows


def labellable_demos(db: Session) -> list[tuple[Demo, str]]:
    """Demos whose frames are published, with the frames stage's version stamp."""
    rows = db.execute(
        select(Demo, DemoStage.finished_at)
        .join(DemoStage, DemoStage.demo_id == Demo.id)
        .where(DemoStage.name == "frames", DemoStage.status == StageStatus.done)
        .order_by(Demo.id)
    ).all()
    return [(d, str(t)) for d, t in rows]


def frames_version(db: Session, demo_id: int) -> str:
    """The frames stage's finish time: a re-run of the stage gives a new version."""
    st = frames_stage_done(db, demo_id)
    return str(st.finished_at) if st else ""
