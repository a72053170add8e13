"""Reviewing demos: the queue that hands each demo to one annotator at a time, verdicts with their
audit trail, and review statistics.

The queue serves ``needs_review`` demos, most flags first, then oldest first. Taking one sets a
lease (``claimed_by``, ``claimed_at``) with a conditional UPDATE, so two annotators asking at the
same moment never get the same demo, on PostgreSQL and SQLite alike; a lease left by someone who
walked away expires after ``CLAIM_TTL``.
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from datetime import datetime, timedelta

from sqlalchemy import and_, func, or_, select, update
from sqlalchemy.orm import Session

from server.models import Demo, DemoStatus, Review, User, Verdict, utcnow

CLAIM_TTL = timedelta(minutes=20)
REVIEWABLE = {DemoStatus.needs_review, DemoStatus.accepted, DemoStatus.discarded}

# Why a reconstruction is discarded; the page offers these, free text goes in the comment.
DISCARD_REASONS = {
    "trajectory_jumps": "the trajectory jumps or slips",
    "wrong_scale": "the scale drifts or segments disagree",
    "incomplete": "large parts are missing (unregistered frames)",
    "bad_video": "dark, blurred, covered lens or dropped frames",
    "wrong_task": "not the task it claims, or the task failed",
    "gripper_wrong": "open/close labels are wrong",
    "other": "something else (say what in the comment)",
}


class ReviewConflict(RuntimeError):
    """The demo cannot take this verdict now (wrong state, or someone else holds it)."""


def _claimable(user: User, now: datetime):
    return or_(Demo.claimed_by_id.is_(None), Demo.claimed_by_id == user.id, Demo.claimed_at < now - CLAIM_TTL)


def claim_next(db: Session, user: User, skip: set[int] | frozenset[int] = frozenset()) -> Demo | None:
    """The next demo for this annotator to review, now leased to them; None when the queue is empty.

    A demo the annotator already holds comes back first (a reload does not lose their place).
    """
    now = utcnow()
    held = db.scalar(
        select(Demo)
        .where(
            Demo.status == DemoStatus.needs_review,
            Demo.claimed_by_id == user.id,
            Demo.claimed_at >= now - CLAIM_TTL,
            Demo.id.not_in(skip or {-1}),
        )
        .order_by(Demo.claimed_at.desc())
        .limit(1)
    )
    if held is not None:
        held.claimed_at = now
        db.commit()
        return held
    for _ in range(20):  # each round loses only to a concurrent claim of the same row
        q = (
            select(Demo.id)
            .where(Demo.status == DemoStatus.needs_review, _claimable(user, now))
            .order_by(Demo.flag_count.desc(), Demo.created_at, Demo.id)
            .limit(1)
        )
        if skip:
            q = q.where(Demo.id.not_in(skip))
        if db.get_bind().dialect.name == "postgresql":
            q = q.with_for_update(skip_locked=True)
        demo_id = db.scalar(q)
        if demo_id is None:
            db.rollback()
            return None
        res = db.execute(
            update(Demo)
            .where(Demo.id == demo_id, Demo.status == DemoStatus.needs_review, _claimable(user, now))
            .values(claimed_by_id=user.id, claimed_at=now)
            .execution_options(synchronize_session=False)
        )
        db.commit()
        if res.rowcount == 1:
            demo = db.get(Demo, demo_id)
            db.refresh(demo)
            return demo
    return None


def claim(db: Session, user: User, demo: Demo) -> Demo:
    """Lease one particular demo (opened from the list); refused while someone else holds it."""
    if demo.status != DemoStatus.needs_review:
        raise ReviewConflict(f"Demo {demo.id} is {demo.status.value}, not waiting for review")
    now = utcnow()
    res = db.execute(
        update(Demo)
        .where(Demo.id == demo.id, _claimable(user, now))
        .values(claimed_by_id=user.id, claimed_at=now)
        .execution_options(synchronize_session=False)
    )
    db.commit()
    db.refresh(demo)
    if res.rowcount != 1:
        raise ReviewConflict(f"Demo {demo.id} is being reviewed by {demo.claimed_by.username}")
    return demo


def release(db: Session, user: User, demo: Demo) -> None:
    """Give a demo back to the queue (skip it) without a verdict; only its holder may."""
    if held_by_other(demo, user):
        who = demo.claimed_by.username if demo.claimed_by else f"user {demo.claimed_by_id}"
        raise ReviewConflict(f"Demo {demo.id} is being reviewed by {who}; only they can hand it back")
    if demo.claimed_by_id == user.id:
        demo.claimed_by_id = demo.claimed_at = None
        db.commit()


def held_by_other(demo: Demo, user: User, now: datetime | None = None) -> bool:
    now = now or utcnow()
    return (
        demo.claimed_by_id is not None
        and demo.claimed_by_id != user.id
        and demo.claimed_at is not None
        and demo.claimed_at >= now - CLAIM_TTL
    )


def record_verdict(
    db: Session, demo: Demo, user: User, verdict: Verdict, reason: str, comment: str, seconds: float | None = None
) -> Review:
    """Accept or discard, keeping the flags the demo had and how long the review took."""
    if demo.status not in REVIEWABLE:
        raise ReviewConflict(f"Demo {demo.id} is {demo.status.value}, not ready for review")
    if held_by_other(demo, user):
        raise ReviewConflict(f"Demo {demo.id} is being reviewed by {demo.claimed_by.username}")
    if verdict == Verdict.discard and reason not in DISCARD_REASONS:
        raise ValueError("A discard needs a reason, one of: " + ", ".join(DISCARD_REASONS))
    if verdict == Verdict.discard and reason == "other" and not comment.strip():
        raise ValueError("Say what is wrong in the comment when the reason is 'other'")
    if verdict == Verdict.accept and reason and reason not in DISCARD_REASONS:
        raise ValueError(f"Unknown reason {reason!r}")
    if seconds is None and demo.claimed_by_id == user.id and demo.claimed_at is not None:
        seconds = (utcnow() - demo.claimed_at).total_seconds()
    review = Review(
        demo=demo,
        reviewer=user,
        verdict=verdict,
        reason=reason,
        comment=comment,
        flags=sorted({f["flag"] for f in demo.quality.get("flags", [])}),
        seconds=seconds,
    )
    db.add(review)
    demo.status = DemoStatus.accepted if verdict == Verdict.accept else DemoStatus.discarded
    demo.claimed_by_id = demo.claimed_at = None
    db.commit()
    return review


def undo_last(db: Session, demo: Demo, user: User) -> Review:
    """Undo one's own latest verdict on this demo; the demo returns to its previous state."""
    active = [r for r in demo.reviews if r.undone_at is None]
    if not active or active[-1].reviewer_id != user.id:
        raise ReviewConflict("No verdict of yours to undo on this demo")
    last = active[-1]
    last.undone_at = utcnow()
    previous = active[-2] if len(active) > 1 else None
    if previous is None:
        demo.status = DemoStatus.needs_review
        demo.claimed_by_id, demo.claimed_at = user.id, utcnow()  # back in the undoer's hands
    else:
        demo.status = DemoStatus.accepted if previous.verdict == Verdict.accept else DemoStatus.discarded
    db.commit()
    return last


def _rate(reviews: list[Review]) -> dict:
    n = len(reviews)
    discarded = sum(r.verdict == Verdict.discard for r in reviews)
    secs = [r.seconds for r in reviews if r.seconds is not None]
    return {
        "reviews": n,
        "discarded": discarded,
        "discard_rate": discarded / n if n else None,
        "median_seconds": statistics.median(secs) if secs else None,
        "mean_seconds": statistics.fmean(secs) if secs else None,
    }


def stats(db: Session, since: datetime | None = None) -> dict:
    """Discard rate overall, by flag and by annotator; time per review. Undone verdicts do not count."""
    q = select(Review).where(Review.undone_at.is_(None))
    if since is not None:
        q = q.where(Review.created_at >= since)
    reviews = list(db.scalars(q))
    # a demo judged twice (a change of mind by someone else) counts by its latest verdict
    latest: dict[int, Review] = {}
    for r in sorted(reviews, key=lambda r: r.created_at):
        latest[r.demo_id] = r
    current = list(latest.values())
    by_flag: dict[str, list[Review]] = defaultdict(list)
    for r in current:
        for f in r.flags or ["(no flag)"]:
            by_flag[f].append(r)
    by_reviewer: dict[int, list[Review]] = defaultdict(list)
    for r in reviews:
        by_reviewer[r.reviewer_id].append(r)
    names = dict(db.execute(select(User.id, User.username).where(User.id.in_(by_reviewer or {-1}))).all())
    by_reason: dict[str, int] = defaultdict(int)
    for r in current:
        if r.verdict == Verdict.discard:
            by_reason[r.reason] += 1
    return {
        "overall": _rate(current),
        "by_flag": {f: _rate(rs) for f, rs in sorted(by_flag.items())},
        "by_reviewer": [
            {"reviewer_id": uid, "username": names.get(uid, "?"), **_rate(rs)}
            for uid, rs in sorted(by_reviewer.items())
        ],
        "by_reason": dict(sorted(by_reason.items())),
        "queue": queue_size(db),
    }


def queue_size(db: Session) -> dict:
    now = utcnow()
    base = select(func.count()).select_from(Demo).where(Demo.status == DemoStatus.needs_review)
    held = db.scalar(base.where(and_(Demo.claimed_by_id.is_not(None), Demo.claimed_at >= now - CLAIM_TTL)))
    total = db.scalar(base)
    flagged = db.scalar(base.where(Demo.flag_count > 0))
    return {"needs_review": total, "flagged": flagged, "in_review": held}
