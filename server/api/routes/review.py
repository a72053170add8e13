"""The review queue, discard reasons, the audit trail and review statistics."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status
from pydantic import BaseModel, Field
from sqlalchemy import func, select
from sqlalchemy.orm import selectinload

from core.flags import registry_json
from server.api.deps import AdminUser, AnnotatorUser, CurrentUser, SessionDep
from server.api.routes.demos import visible_demo
from server.api.schemas import DemoOut, Page, ReviewOut, Strict
from server.models import Demo, Review
from server.review import DISCARD_REASONS, ReviewConflict, claim, claim_next, queue_size, release, stats

router = APIRouter(prefix="/api/review", tags=["review"])


class NextIn(Strict):
    skip: list[int] = Field(default_factory=list, max_length=1000, description="demo ids to pass over")


class NextOut(BaseModel):
    demo: DemoOut | None
    queue: dict[str, int]


@router.post("/next", response_model=NextOut)
def next_demo(user: AnnotatorUser, db: SessionDep, body: NextIn | None = None) -> dict:
    """Take the next demo to review (flagged first, oldest first); it is yours for 20 minutes and
    nobody else is handed it meanwhile. Returns the one you already hold, if any."""
    demo = claim_next(db, user, set(body.skip) if body else set())
    return {"demo": demo, "queue": queue_size(db)}


@router.get("/queue")
def queue(user: AnnotatorUser, db: SessionDep) -> dict[str, int]:
    """How many demos wait for review, how many of them are flagged, how many are being reviewed."""
    return queue_size(db)


@router.post("/{demo_id}/claim", response_model=DemoOut)
def claim_demo(demo_id: int, user: AnnotatorUser, db: SessionDep) -> Demo:
    """Take a particular demo (opened from the list) so the queue hands it to nobody else."""
    demo = visible_demo(db, user, demo_id)
    try:
        return claim(db, user, demo)
    except ReviewConflict as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e


@router.post("/{demo_id}/release", status_code=status.HTTP_204_NO_CONTENT)
def release_demo(demo_id: int, user: AnnotatorUser, db: SessionDep) -> None:
    """Hand a demo back to the queue without a verdict (409 when someone else holds it)."""
    try:
        release(db, user, visible_demo(db, user, demo_id))
    except ReviewConflict as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e


@router.get("/reasons")
def reasons(user: CurrentUser) -> dict[str, str]:
    """Discard reasons: code → what it means (demonstrators read them on their discarded demos)."""
    return DISCARD_REASONS


class QualityFlagOut(BaseModel):
    name: str
    title: str
    measures: str
    why: str
    thresholds: dict[str, float]


@router.get("/flags", response_model=list[QualityFlagOut])
def quality_flags(user: CurrentUser) -> list[dict]:
    """The quality flags the pipeline raises: what each measures, why it makes a demo unreliable, and
    where it is raised (the registry in ``core.flags``)."""
    return registry_json()


@router.get("/stats")
def review_stats(admin: AdminUser, db: SessionDep, since: datetime | None = None) -> dict:
    """Discard rate overall, by quality flag, by reason and by annotator, and time per review."""
    return stats(db, since)


@router.get("/audit", response_model=Page[ReviewOut])
def audit(
    admin: AdminUser,
    db: SessionDep,
    demo_id: int | None = None,
    reviewer_id: int | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> dict:
    """Every verdict ever given, newest first, undone ones included (with when they were undone)."""
    q = select(Review)
    if demo_id is not None:
        q = q.where(Review.demo_id == demo_id)
    if reviewer_id is not None:
        q = q.where(Review.reviewer_id == reviewer_id)
    total = db.scalar(select(func.count()).select_from(q.subquery()))
    rows = db.scalars(
        q.options(selectinload(Review.reviewer))
        .order_by(Review.created_at.desc(), Review.id.desc())
        .limit(limit)
        .offset(offset)
    )
    return {"items": list(rows), "total": total, "limit": limit, "offset": offset}
