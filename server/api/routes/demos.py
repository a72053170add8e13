"""Demos: list and inspect; annotators' verdicts. Demonstrators see only their own demos."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.api.deps import AnnotatorUser, CurrentUser, SessionDep
from server.api.schemas import DemoDetail, DemoOut, Page, ReviewIn, ReviewOut
from server.models import ROLE_RANK, Demo, DemoStatus, Review, Role, Task, User, Verdict, utcnow

router = APIRouter(prefix="/api/demos", tags=["demos"])

REVIEWABLE = {DemoStatus.needs_review, DemoStatus.accepted, DemoStatus.discarded}
SORTS = {
    "created": Demo.created_at,
    "updated": Demo.updated_at,
    "status": Demo.status,
    "task": Demo.task,
    "id": Demo.id,
}


def visible_demo(db: Session, user: User, demo_id: int) -> Demo:
    demo = db.get(Demo, demo_id)
    # Someone else's demo is reported as missing to a demonstrator: ids do not leak existence.
    if demo is None or (ROLE_RANK[user.role] < ROLE_RANK[Role.annotator] and demo.owner_id != user.id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No demo {demo_id}")
    return demo


@router.get("", response_model=Page[DemoOut])
def list_demos(
    user: CurrentUser,
    db: SessionDep,
    status_: Annotated[DemoStatus | None, Query(alias="status")] = None,
    task: Task | None = None,
    owner_id: int | None = None,
    sort: Literal["created", "updated", "status", "task", "id"] = "created",
    order: Literal["asc", "desc"] = "desc",
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> dict:
    q = select(Demo)
    if ROLE_RANK[user.role] < ROLE_RANK[Role.annotator]:
        q = q.where(Demo.owner_id == user.id)
    elif owner_id is not None:
        q = q.where(Demo.owner_id == owner_id)
    if status_ is not None:
        q = q.where(Demo.status == status_)
    if task is not None:
        q = q.where(Demo.task == task)
    total = db.scalar(select(func.count()).select_from(q.subquery()))
    col = SORTS[sort]
    q = q.order_by(col.asc() if order == "asc" else col.desc(), Demo.id.desc())
    rows = db.execute(q.limit(limit).offset(offset)).scalars()
    return {"items": list(rows), "total": total, "limit": limit, "offset": offset}


@router.get("/{demo_id}", response_model=DemoDetail)
def get_demo(demo_id: int, user: CurrentUser, db: SessionDep) -> Demo:
    return visible_demo(db, user, demo_id)


@router.get("/{demo_id}/reviews", response_model=list[ReviewOut])
def list_reviews(demo_id: int, user: AnnotatorUser, db: SessionDep) -> list[Review]:
    return visible_demo(db, user, demo_id).reviews


@router.post("/{demo_id}/reviews", response_model=ReviewOut, status_code=status.HTTP_201_CREATED)
def add_review(demo_id: int, body: ReviewIn, user: AnnotatorUser, db: SessionDep) -> Review:
    demo = visible_demo(db, user, demo_id)
    if demo.status not in REVIEWABLE:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"Demo {demo_id} is {demo.status.value}, not ready for review"
        )
    if body.verdict == Verdict.discard and not body.reason:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "A discard needs a reason")
    review = Review(demo=demo, reviewer=user, verdict=body.verdict, reason=body.reason, comment=body.comment)
    db.add(review)
    demo.status = DemoStatus.accepted if body.verdict == Verdict.accept else DemoStatus.discarded
    db.commit()
    return review


@router.post("/{demo_id}/reviews/undo", response_model=ReviewOut)
def undo_review(demo_id: int, user: AnnotatorUser, db: SessionDep) -> Review:
    """Undo one's own latest verdict on this demo; the demo returns to its previous state."""
    demo = visible_demo(db, user, demo_id)
    active = [r for r in demo.reviews if r.undone_at is None]
    if not active or active[-1].reviewer_id != user.id:
        raise HTTPException(status.HTTP_409_CONFLICT, "No verdict of yours to undo on this demo")
    last = active[-1]
    last.undone_at = utcnow()
    previous = active[-2] if len(active) > 1 else None
    if previous is None:
        demo.status = DemoStatus.needs_review
    else:
        demo.status = DemoStatus.accepted if previous.verdict == Verdict.accept else DemoStatus.discarded
    db.commit()
    return last
