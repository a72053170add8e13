"""Versioned fingertip detectors made by ``train_fingers`` jobs; admins accept or reject them.

The pipeline's fingers stage uses the newest accepted version (``DEMOAT_FINGER_MODEL`` when none is).
Train one with ``POST /api/jobs {"kind": "train_fingers", "params": {"steps": 800}}``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, ConfigDict, field_validator
from sqlalchemy import select

from server.api.deps import AdminUser, AnnotatorUser, SessionDep
from server.models import FingerModel, ModelStatus, User, utcnow

router = APIRouter(prefix="/api/finger-models", tags=["finger models"])


class FingerModelOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    version: int
    status: ModelStatus
    metrics: dict[str, Any]
    n_labels: int
    job_id: int | None
    created_at: datetime
    accepted_at: datetime | None
    accepted_by: str | None = None
    in_use: bool = False

    @field_validator("accepted_by", mode="before")
    @classmethod
    def _name(cls, v):
        return getattr(v, "username", v)


def _out(db, m: FingerModel, in_use: int | None) -> dict:
    who = db.get(User, m.accepted_by_id) if m.accepted_by_id else None
    out = FingerModelOut.model_validate(m).model_dump()
    out.update(accepted_by=who.username if who else None, in_use=m.version == in_use)
    return out


def _in_use(db) -> int | None:
    return db.scalar(
        select(FingerModel.version)
        .where(FingerModel.status == ModelStatus.accepted)
        .order_by(FingerModel.version.desc())
        .limit(1)
    )


def _get(db, version: int) -> FingerModel:
    m = db.execute(select(FingerModel).where(FingerModel.version == version)).scalar_one_or_none()
    if m is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No finger model version {version}")
    return m


@router.get("", response_model=list[FingerModelOut])
def list_models(user: AnnotatorUser, db: SessionDep) -> list[dict]:
    """Newest first; ``in_use`` marks the one the pipeline runs."""
    in_use = _in_use(db)
    rows = db.execute(select(FingerModel).order_by(FingerModel.version.desc())).scalars()
    return [_out(db, m, in_use) for m in rows]


@router.get("/{version}", response_model=FingerModelOut)
def get_model(version: int, user: AnnotatorUser, db: SessionDep) -> dict:
    return _out(db, _get(db, version), _in_use(db))


@router.post("/{version}/accept", response_model=FingerModelOut)
def accept_model(version: int, admin: AdminUser, db: SessionDep) -> dict:
    m = _get(db, version)
    if m.status == ModelStatus.accepted:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Finger model v{version} is already accepted")
    m.status, m.accepted_at, m.accepted_by_id = ModelStatus.accepted, utcnow(), admin.id
    db.commit()
    return _out(db, m, _in_use(db))


@router.post("/{version}/reject", response_model=FingerModelOut)
def reject_model(version: int, admin: AdminUser, db: SessionDep) -> dict:
    """Rejecting the model in use puts the previous accepted one back in the pipeline."""
    m = _get(db, version)
    if m.status == ModelStatus.rejected:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Finger model v{version} is already rejected")
    m.status = ModelStatus.rejected
    db.commit()
    return _out(db, m, _in_use(db))
