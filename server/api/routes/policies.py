"""The policy registry: versions made by ``train_policy`` jobs, their offline metrics and loss
curves; admins accept or reject them. Train one with
``POST /api/jobs {"kind": "train_policy", "params": {"dataset_id": 1, "model": "paper"}}``.

A robot controller fetches a policy's checkpoint archive by a signed URL (``archive_url``): it
names the version, expires, and is checked with the server's secret, so the controller needs no
user's token; the archive's sha256 travels beside it and the controller checks it before unpacking.
"""

from __future__ import annotations

import hmac
import json
import time
from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, ConfigDict
from sqlalchemy import select

from server.api.deps import AdminUser, SessionDep, SettingsDep, get_current_user
from server.models import ROLE_RANK, Job, ModelStatus, Policy, Role, utcnow
from server.registry import archive_signature
from server.settings import Settings
from server.storage import BlobNotFound, LocalBlobStore, get_blob_store

router = APIRouter(prefix="/api/policies", tags=["policies"])


class PolicyOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    version: int
    status: ModelStatus
    task: str
    model: str
    dataset_id: int | None
    archive_sha256: str | None
    config: dict[str, Any]
    metrics: dict[str, Any]
    job_id: int | None
    created_at: datetime
    accepted_at: datetime | None
    in_use: bool = False


def _get(db, version: int) -> Policy:
    p = db.execute(select(Policy).where(Policy.version == version)).scalar_one_or_none()
    if p is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No policy version {version}")
    return p


def _in_use(db) -> dict[str, int]:
    """The newest accepted version per task."""
    rows = db.execute(select(Policy.task, Policy.version).where(Policy.status == ModelStatus.accepted)).all()
    out: dict[str, int] = {}
    for task, version in rows:
        out[task.value] = max(out.get(task.value, 0), version)
    return out


def _out(p: Policy, in_use: dict[str, int]) -> dict:
    out = PolicyOut.model_validate(p).model_dump()
    out["in_use"] = in_use.get(p.task.value) == p.version
    return out


@router.get("", response_model=list[PolicyOut])
def list_policies(admin: AdminUser, db: SessionDep) -> list[dict]:
    """Newest first; ``in_use`` marks each task's newest accepted version."""
    in_use = _in_use(db)
    return [_out(p, in_use) for p in db.scalars(select(Policy).order_by(Policy.version.desc()))]


@router.get("/{version}", response_model=PolicyOut)
def get_policy(version: int, admin: AdminUser, db: SessionDep) -> dict:
    return _out(_get(db, version), _in_use(db))


def _verdict(db, version: int, admin, accept: bool) -> dict:
    p = _get(db, version)
    wanted = ModelStatus.accepted if accept else ModelStatus.rejected
    if p.status == wanted:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Policy v{version} is already {wanted.value}")
    p.status = wanted
    p.accepted_at, p.accepted_by_id = (utcnow(), admin.id) if accept else (None, None)
    db.commit()
    return _out(p, _in_use(db))


@router.post("/{version}/accept", response_model=PolicyOut)
def accept_policy(version: int, admin: AdminUser, db: SessionDep) -> dict:
    return _verdict(db, version, admin, True)


@router.post("/{version}/reject", response_model=PolicyOut)
def reject_policy(version: int, admin: AdminUser, db: SessionDep) -> dict:
    return _verdict(db, version, admin, False)


def _read_json(settings: Settings, key: str):
    try:
        return json.loads(get_blob_store(settings.storage_dir).read_bytes(key))
    except BlobNotFound:
        return None


@router.get("/{version}/curves")
def policy_curves(version: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> dict:
    """Training and validation loss per step (``[[step, loss], …]``)."""
    p = _get(db, version)
    curves = _read_json(settings, f"{p.key}/curves.json") or {"train": [], "val": []}
    return {"version": version, **curves}


@router.get("/{version}/predictions")
def policy_predictions(version: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> dict:
    """Predicted against recorded actions over a held-out episode's frames (made by the training job)."""
    p = _get(db, version)
    data = _read_json(settings, f"{p.key}/heldout_predictions.json")
    if data is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Policy v{version} has no held-out predictions")
    return data


@router.get("/{version}/archive.tar", response_class=Response)
def policy_archive(
    version: int,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    expires: int | None = None,
    sig: str | None = None,
) -> Response:
    """The checkpoint folder as a tar: for an admin, or with a valid signature (robot controllers)."""
    if sig is None or expires is None:
        user = get_current_user(request, db)  # 401 without credentials
        if ROLE_RANK[user.role] < ROLE_RANK[Role.admin]:
            raise HTTPException(status.HTTP_403_FORBIDDEN, "Only admins, or a signed link, may fetch a policy")
    else:
        good = archive_signature(settings.resolved_secret_key(), version, expires)
        if not hmac.compare_digest(good.encode(), sig.encode()) or expires < time.time():
            raise HTTPException(status.HTTP_403_FORBIDDEN, "This policy link is invalid or has expired")
    p = _get(db, version)
    store = get_blob_store(settings.storage_dir)
    name = f"policy-v{version}.tar"
    if isinstance(store, LocalBlobStore):
        return FileResponse(store.path(f"{p.key}.tar"), media_type="application/x-tar", filename=name)
    return Response(
        store.read_bytes(f"{p.key}.tar"),
        media_type="application/x-tar",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


jobs_router = APIRouter(prefix="/api/jobs", tags=["jobs"])


@jobs_router.get("/{job_id}/curves")
def job_curves(job_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> dict:
    """A training job's loss curves so far (updated every few seconds while it runs)."""
    if db.get(Job, job_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    curves = _read_json(settings, f"jobs/{job_id}/curves.json") or {"train": [], "val": []}
    return {"job_id": job_id, **curves}


@jobs_router.get("/{job_id}/study")
def job_study(job_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> dict:
    """A policy study's finished runs so far (each: augmentations, fraction, seed, BC-MSE and more)."""
    if db.get(Job, job_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    store = get_blob_store(settings.storage_dir)
    runs = [json.loads(store.read_bytes(k)) for k in sorted(store.list(f"studies/job{job_id}"))]
    return {"job_id": job_id, "runs": runs}
