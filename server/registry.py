"""Versioned models in the database and the blob store: where each version's files live, which
version is in use (the newest accepted one), and signed links to a policy's checkpoint archive.
Shared by the API and the jobs (training, deployment)."""

from __future__ import annotations

import hashlib
import hmac
import time

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import FingerModel, ModelStatus, Policy
from server.settings import Settings

ARCHIVE_TTL_S = 6 * 3600


def finger_model_prefix(version: int) -> str:
    return f"finger-models/v{version}"


def newest_accepted_finger_model(db: Session) -> FingerModel | None:
    return db.execute(
        select(FingerModel)
        .where(FingerModel.status == ModelStatus.accepted)
        .order_by(FingerModel.version.desc())
        .limit(1)
    ).scalar_one_or_none()


def archive_signature(secret: str, version: int, expires: int) -> str:
    return hmac.new(secret.encode(), f"policy-archive:{version}:{expires}".encode(), hashlib.sha256).hexdigest()


def archive_url(settings: Settings, p: Policy, ttl_s: int = ARCHIVE_TTL_S, base_url: str | None = None) -> str:
    """A URL for ``p``'s checkpoint archive that works without a login until it expires, at
    ``base_url`` (default ``DEMOAT_PUBLIC_BASE_URL``)."""
    expires = int(time.time()) + ttl_s
    sig = archive_signature(settings.resolved_secret_key(), p.version, expires)
    base = (base_url or settings.public_base_url).rstrip("/")
    return f"{base}/api/policies/{p.version}/archive.tar?expires={expires}&sig={sig}"
