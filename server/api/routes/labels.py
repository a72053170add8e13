"""Fingertip labels: annotators label demo frames, pick what to label next, export and import COCO.

Coordinates are pixels of the demo's full-resolution frames (see ``server/labels.py``).
"""

from __future__ import annotations

import json
from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from server import labels as L
from server.api.deps import AnnotatorUser, SessionDep, SettingsDep
from server.api.schemas import Page
from server.demo_frames import demo_frames as demo_frames_of
from server.demo_frames import frame_size, frames_stage_done
from server.models import Demo, FingerLabel, utcnow
from server.registry import newest_accepted_finger_model
from server.storage import get_blob_store

router = APIRouter(prefix="/api/labels", tags=["labels"])


class Tip(BaseModel):
    model_config = ConfigDict(extra="forbid")
    u: float = Field(ge=-1e5, le=1e5, description="x in full-resolution frame pixels")
    v: float = Field(ge=-1e5, le=1e5, description="y in full-resolution frame pixels")
    visibility: Literal["visible", "occluded", "out_of_frame"] = "visible"


class LabelIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    tips: list[Tip] = Field(min_length=2, max_length=2, description="left tip, then right tip")
    gripper: Literal[0, 1] | None = Field(default=None, description="1 closed, 0 open, null unknown")


class LabelOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    demo_id: int
    frame: int
    tips: list[Tip]
    gripper: int | None
    source: str
    labelled_by: str | None
    created_at: datetime
    updated_at: datetime

    @field_validator("labelled_by", mode="before")
    @classmethod
    def _name(cls, v):
        return getattr(v, "username", v)


class Prediction(BaseModel):
    tips: list[Tip]
    gripper: int
    confidence: float
    model_version: int | None


class NextFrame(BaseModel):
    demo_id: int
    frame: int
    name: str
    stamp: float
    frames: int
    scene: str
    task: str
    width: int
    height: int
    prediction: Prediction | None
    reason: str


class NextFrames(BaseModel):
    items: list[NextFrame]
    model_version: int | None


class LabelSummary(BaseModel):
    total: int
    goal: int
    remaining: int
    closed: int
    open: int
    gripper_unknown: int
    demos: int
    scenes: int
    by_labeller: dict[str, int]
    model_version: int | None


class FrameInfo(BaseModel):
    frame: int
    name: str
    stamp: float
    label: LabelOut | None
    prediction: Prediction | None


class DemoFrames(BaseModel):
    demo_id: int
    task: str
    scene: str
    width: int
    height: int
    frames: list[FrameInfo]
    model_version: int | None


class ImportResult(BaseModel):
    created: int
    updated: int
    skipped: int


def _frames_or_404(db: Session, settings, demo_id: int) -> tuple[Demo, list[dict]]:
    demo = db.get(Demo, demo_id)
    if demo is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No demo {demo_id}")
    st = frames_stage_done(db, demo_id)
    rows = demo_frames_of(get_blob_store(settings.storage_dir), demo_id, str(st.finished_at)) if st else None
    if rows is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"Demo {demo_id} has no frames yet (its frames stage has not finished)"
        )
    return demo, rows


def _label(db: Session, demo_id: int, frame: int) -> FingerLabel | None:
    return db.execute(
        select(FingerLabel).where(FingerLabel.demo_id == demo_id, FingerLabel.frame == frame)
    ).scalar_one_or_none()


@router.get("", response_model=Page[LabelOut])
def list_labels(
    user: AnnotatorUser,
    db: SessionDep,
    demo_id: int | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> dict:
    q = select(FingerLabel)
    if demo_id is not None:
        q = q.where(FingerLabel.demo_id == demo_id)
    total = db.scalar(select(func.count()).select_from(q.subquery()))
    rows = db.execute(
        q.options(selectinload(FingerLabel.labelled_by))
        .order_by(FingerLabel.demo_id, FingerLabel.frame)
        .limit(limit)
        .offset(offset)
    ).scalars()
    return {"items": list(rows), "total": total, "limit": limit, "offset": offset}


@router.get("/summary", response_model=LabelSummary)
def label_summary(user: AnnotatorUser, db: SessionDep) -> dict:
    """Counts toward the labelled-set goal (155 frames, as in the paper), by gripper state and labeller."""
    return L.summary(db)


@router.get("/next", response_model=NextFrames)
def next_frames(
    user: AnnotatorUser,
    db: SessionDep,
    settings: SettingsDep,
    limit: Annotated[int, Query(ge=1, le=100)] = 10,
    demo_id: int | None = None,
    skip: Annotated[list[str], Query(description="demo_id:frame pairs the client already holds")] = [],  # noqa: B006
) -> dict:
    """Unlabelled frames to label next: the accepted detector's least confident first, with its
    prediction to correct; before any detector, a spread over scenes, demos, time and gripper states."""
    exclude = set()
    for s in skip[:500]:
        a, _, b = s.partition(":")
        if not (a.isascii() and b.isascii() and a.isdigit() and b.isdigit()):
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"skip must be 'demo_id:frame', not {s[:40]!r}")
        exclude.add((int(a), int(b)))
    return L.next_frames(db, get_blob_store(settings.storage_dir), limit=limit, demo_id=demo_id, exclude=exclude)


@router.get("/export")
def export_labels(user: AnnotatorUser, db: SessionDep, settings: SettingsDep, demo_id: int | None = None) -> Response:
    """Every label (or one demo's) as a COCO keypoints file to download."""
    q = select(FingerLabel).options(selectinload(FingerLabel.labelled_by), selectinload(FingerLabel.demo))
    if demo_id is not None:
        q = q.where(FingerLabel.demo_id == demo_id)
    rows = list(db.execute(q.order_by(FingerLabel.demo_id, FingerLabel.frame)).scalars())
    data = L.export_coco(db, get_blob_store(settings.storage_dir), rows)
    name = f"demoat-finger-labels{'-demo' + str(demo_id) if demo_id else ''}.json"
    return Response(
        json.dumps(data, indent=1),
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.post("/import", response_model=ImportResult)
async def import_labels(
    request: Request,
    user: AnnotatorUser,
    db: SessionDep,
    settings: SettingsDep,
    replace: bool = False,
) -> dict:
    """Labels from a COCO keypoints file (the body). Frames are named by ``images[].demo_id`` and
    ``frame``, or by a ``file_name`` like ``demos/<id>/frames/full/<name>.jpg`` as exported.
    Existing labels stay unless ``replace``; the whole file is checked before anything is stored."""
    body = await request.body()
    # the checks and the database work block: on the thread pool, not the event loop
    return await run_in_threadpool(_import_labels, body, user, db, settings, replace)


def _import_labels(body: bytes, user, db: Session, settings, replace: bool) -> dict:
    try:
        data = json.loads(body)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"The body is not JSON: {e}") from e
    try:
        parsed = L.parse_coco(db, get_blob_store(settings.storage_dir), data)
    except L.LabelError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"Cannot import: {e}") from e
    people = L.labeller_ids(db, {p.labeller for p in parsed if p.labeller})
    created = updated = skipped = 0
    for p in parsed:
        row = _label(db, p.demo_id, p.frame)
        if row is not None and not replace:
            skipped += 1
            continue
        if row is None:
            row = FingerLabel(demo_id=p.demo_id, frame=p.frame, created_at=p.labelled_at or utcnow())
            db.add(row)
            created += 1
        else:
            updated += 1
        row.tips, row.gripper, row.source = p.tips, p.gripper, "import"
        row.labelled_by_id = people.get(p.labeller, user.id)
        row.updated_at = p.labelled_at or utcnow()
    db.commit()
    return {"created": created, "updated": updated, "skipped": skipped}


@router.get("/demos/{demo_id}", response_model=DemoFrames)
def demo_frames(demo_id: int, user: AnnotatorUser, db: SessionDep, settings: SettingsDep) -> dict:
    """A demo's frames for the labelling page: each with its label and the detector's prediction."""
    demo, rows = _frames_or_404(db, settings, demo_id)
    store = get_blob_store(settings.storage_dir)
    labels = {
        lab.frame: lab
        for lab in db.execute(
            select(FingerLabel).options(selectinload(FingerLabel.labelled_by)).where(FingerLabel.demo_id == demo_id)
        ).scalars()
    }
    model = newest_accepted_finger_model(db)
    preds = (L.model_predictions(store, model).get(demo_id) if model else None) or L.pipeline_predictions(store, demo)
    w, h = frame_size(demo)
    return {
        "demo_id": demo.id,
        "task": demo.task.value,
        "scene": demo.scene,
        "width": w,
        "height": h,
        "model_version": model.version if model else None,
        "frames": [
            {
                "frame": i,
                "name": r["name"],
                "stamp": r["stamp"],
                "label": labels.get(i),
                "prediction": L.prediction_for_label(preds[i], model.version if model else None)
                if i in preds
                else None,
            }
            for i, r in enumerate(rows)
        ],
    }


@router.get("/demos/{demo_id}/frames/{frame}", response_model=LabelOut)
def get_label(demo_id: int, frame: int, user: AnnotatorUser, db: SessionDep) -> FingerLabel:
    lab = _label(db, demo_id, frame)
    if lab is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Frame {frame} of demo {demo_id} has no label")
    return lab


@router.put("/demos/{demo_id}/frames/{frame}", response_model=LabelOut)
def put_label(
    demo_id: int,
    frame: int,
    body: LabelIn,
    user: AnnotatorUser,
    db: SessionDep,
    settings: SettingsDep,
    response: Response,
) -> FingerLabel:
    """Create or replace the label of one frame; the label records who made it and when."""
    demo, rows = _frames_or_404(db, settings, demo_id)
    if not 0 <= frame < len(rows):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"Demo {demo_id} has frames 0–{len(rows) - 1}; there is no frame {frame}",
        )
    tips = [t.model_dump() for t in body.tips]
    try:
        L.check_tips(tips, frame_size(demo))
    except L.LabelError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    lab = _label(db, demo_id, frame)
    if lab is None:
        lab = FingerLabel(demo_id=demo_id, frame=frame)
        db.add(lab)
        response.status_code = status.HTTP_201_CREATED
    lab.tips, lab.gripper, lab.source, lab.labelled_by_id = tips, body.gripper, "human", user.id
    lab.updated_at = utcnow()
    db.commit()
    db.refresh(lab)
    return lab


@router.delete("/demos/{demo_id}/frames/{frame}", status_code=status.HTTP_204_NO_CONTENT)
def delete_label(demo_id: int, frame: int, user: AnnotatorUser, db: SessionDep) -> Response:
    lab = _label(db, demo_id, frame)
    if lab is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Frame {frame} of demo {demo_id} has no label")
    db.delete(lab)
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
