"""Datasets: admins freeze accepted demos into immutable, versioned snapshots.

``POST /api/datasets`` checks the selection and the split protocol, records the dataset with the
next version and launches its ``build_dataset`` job; the snapshot (``policy/snapshot.py``'s folder
format, content-hashed) then lies under ``datasets/v<version>/`` in the blob store, with a tar of it
for download. Training jobs name a dataset by id.
"""

from __future__ import annotations

import io
import json
from datetime import datetime
from typing import Any

import numpy as np
import sqlalchemy.exc
from fastapi import APIRouter, HTTPException, Query, status
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select

from core.training import TrainingParamsError
from server.api.deps import AdminUser, SessionDep, SettingsDep
from server.api.schemas import Strict
from server.demo_selection import Selection, SplitProtocol, accepted_demos
from server.models import Dataset, DatasetStatus, JobKind
from server.queue import BrokerUnavailable, launch_job
from server.storage import BlobNotFound, LocalBlobStore, get_blob_store

router = APIRouter(prefix="/api/datasets", tags=["datasets"])
EPISODE_NAME = r"^[A-Za-z0-9_.-]{1,100}$"
FRAME_NAME = r"^[0-9]{6}\.jpg$"


class DatasetCreate(Strict):
    name: str = Field(default="", max_length=200)
    selection: dict[str, Any]
    splits: dict[str, Any] = Field(default_factory=dict)


class DatasetOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    version: int
    name: str
    task: str
    status: DatasetStatus
    selection: dict[str, Any]
    splits: dict[str, Any]
    counts: dict[str, Any]
    content_hash: str | None
    size_bytes: int | None
    error: str | None
    job_id: int | None
    created_at: datetime


def _get(db, dataset_id: int) -> Dataset:
    ds = db.get(Dataset, dataset_id)
    if ds is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No dataset {dataset_id}")
    return ds


def _ready(ds: Dataset) -> Dataset:
    if ds.status != DatasetStatus.ready:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"Dataset {ds.id} is {ds.status.value}, not ready" + (f": {ds.error}" if ds.error else ""),
        )
    return ds


@router.post("", response_model=DatasetOut, status_code=status.HTTP_201_CREATED)
def create_dataset(body: DatasetCreate, admin: AdminUser, db: SessionDep) -> Dataset:
    """Freeze the accepted demos that ``selection`` describes (task; scenes, objects, devices, dates or
    demo ids), split by ``splits`` (held-out scenes and objects, random test and validation fractions,
    seed), into the next version. 422 when nothing matches or the protocol cannot work."""
    try:
        sel, protocol = Selection.parse(body.selection), SplitProtocol.parse(body.splits)
    except TrainingParamsError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    demos = accepted_demos(db, sel)
    if not demos:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            "No accepted demo matches the selection: accept demos in review, or widen it",
        )
    held = set(protocol.test_scenes) | set(protocol.test_objects)
    if held and not any(d.scene in held or held.intersection(d.objects or []) for d in demos):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            "The held-out scenes and objects match none of the selected demos: the test split "
            "would be empty; name scenes or objects that the selection contains",
        )
    if held and all(d.scene in held or held.intersection(d.objects or []) for d in demos):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, "Every selected demo is held out: the training split would be empty"
        )
    for _ in range(5):
        version = (db.scalar(select(func.max(Dataset.version))) or 0) + 1
        ds = Dataset(
            version=version,
            name=body.name,
            task=sel.task,
            selection=sel.to_json(),
            splits=protocol.to_json(),
            created_by_id=admin.id,
            counts={"demos": len(demos)},
        )
        db.add(ds)
        try:
            db.commit()
            break
        except sqlalchemy.exc.IntegrityError:
            db.rollback()
    else:
        raise HTTPException(status.HTTP_409_CONFLICT, "Could not claim a dataset version; try again")
    try:
        job = launch_job(db, JobKind.build_dataset, {"dataset_id": ds.id}, admin)
    except BrokerUnavailable as e:
        ds.status, ds.error = DatasetStatus.failed, str(e)
        db.commit()
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e
    ds.job_id = job.id
    db.commit()
    return ds


@router.get("", response_model=list[DatasetOut])
def list_datasets(admin: AdminUser, db: SessionDep) -> list[Dataset]:
    """Newest first."""
    return list(db.scalars(select(Dataset).order_by(Dataset.version.desc())))


@router.get("/{dataset_id}", response_model=DatasetOut)
def get_dataset(dataset_id: int, admin: AdminUser, db: SessionDep) -> Dataset:
    return _get(db, dataset_id)


def _manifest(store, ds: Dataset) -> dict:
    return json.loads(store.read_bytes(f"{ds.key}/manifest.json"))


@router.get("/{dataset_id}/samples")
def dataset_samples(
    dataset_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep, n: int = Query(6, ge=1, le=24)
) -> dict:
    """A few frames spread over the episodes, each with its action (normalised translation, 6D
    rotation, gripper at t+1) for the page to draw."""
    ds = _ready(_get(db, dataset_id))
    store = get_blob_store(settings.storage_dir)
    episodes = _manifest(store, ds)["episodes"]
    picks = [episodes[i] for i in np.linspace(0, len(episodes) - 1, min(n, len(episodes))).round().astype(int)]
    out = []
    for ep in picks:
        actions = np.load(io.BytesIO(store.read_bytes(f"{ds.key}/episodes/{ep['id']}/actions.npy")))
        t = len(actions) // 2
        out.append(
            {
                "episode": ep["id"],
                "split": ep["split"],
                "scene": ep["scene"],
                "objects": ep["objects"],
                "frame": t,
                "image": f"/api/datasets/{ds.id}/frames/{ep['id']}/{t:06d}.jpg",
                "action": [round(float(v), 5) for v in actions[t]],
            }
        )
    return {"dataset_id": ds.id, "version": ds.version, "samples": out}


@router.get("/{dataset_id}/frames/{episode}/{name}", response_class=Response)
def dataset_frame(
    dataset_id: int,
    admin: AdminUser,
    db: SessionDep,
    settings: SettingsDep,
    episode: str = PathParam(pattern=EPISODE_NAME),
    name: str = PathParam(pattern=FRAME_NAME),
) -> Response:
    ds = _ready(_get(db, dataset_id))
    try:
        data = get_blob_store(settings.storage_dir).read_bytes(f"{ds.key}/episodes/{episode}/frames/{name}")
    except BlobNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No frame {name} in episode {episode}") from e
    return Response(data, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=86400, immutable"})


@router.get("/{dataset_id}/download", response_class=Response)
def download_dataset(dataset_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> Response:
    """The whole snapshot folder as a tar (``v<version>/manifest.json``, ``v<version>/episodes/…``)."""
    ds = _ready(_get(db, dataset_id))
    store = get_blob_store(settings.storage_dir)
    name = f"dataset-v{ds.version}.tar"
    if isinstance(store, LocalBlobStore):  # streamed from disk, not read into memory
        return FileResponse(store.path(f"{ds.key}.tar"), media_type="application/x-tar", filename=name)
    return Response(
        store.read_bytes(f"{ds.key}.tar"),
        media_type="application/x-tar",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )
