"""Versioned models in the database and the blob store: where each version's files live and which
version is in use (the newest accepted one). Shared by the API and the training jobs."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import FingerModel, ModelStatus


def finger_model_prefix(version: int) -> str:
    return f"finger-models/v{version}"


def newest_accepted_finger_model(db: Session) -> FingerModel | None:
    return db.execute(select(FingerModel).where(FingerModel.status == ModelStatus.accepted)
                      .order_by(FingerModel.version.desc()).limit(1)).scalar_one_or_none()
