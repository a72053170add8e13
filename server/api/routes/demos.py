"""Demos: list and inspect; annotators' verdicts. Demonstrators see only their own demos."""

from __future__ import annotations

import mimetypes
import uuid
from typing import Annotated, Literal
from urllib.parse import quote

from fastapi import APIRouter, File, Form, HTTPException, Query, Response, UploadFile, status
from fastapi.responses import FileResponse, StreamingResponse
from pydantic import BaseModel
from sqlalchemy import String, cast, func, select
from sqlalchemy.orm import Session, selectinload

from server.api.deps import AdminUser, AnnotatorUser, CurrentUser, SessionDep, SettingsDep
from server.api.schemas import DemoDetail, DemoOut, Page, ReviewIn, ReviewOut
from server.models import ROLE_RANK, Demo, DemoStatus, Review, Role, Task, User
from server.queue import BrokerUnavailable, retry_pipeline, start_pipeline
from server.review import ReviewConflict, record_verdict, undo_last
from server.storage import BlobNotFound, LocalBlobStore, StorageError, demo_prefix, derived_key, get_blob_store
from server.timeline import TimelineMissing, load_timeline
from server.uploads import DemoFields, UploadError, complete

router = APIRouter(prefix="/api/demos", tags=["demos"])

SORTS = {
    "created": Demo.created_at,
    "updated": Demo.updated_at,
    "status": Demo.status,
    "task": Demo.task,
    "scene": Demo.scene,
    "flags": Demo.flag_count,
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
    scene: Annotated[str | None, Query(max_length=200)] = None,
    flagged: bool | None = None,
    flag: Annotated[str | None, Query(pattern=r"^[a-z_]{1,40}$", description="demos raising this flag")] = None,
    sort: Literal["created", "updated", "status", "task", "scene", "flags", "id"] = "created",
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
    if scene:
        q = q.where(Demo.scene == scene)
    if flagged is not None:
        q = q.where(Demo.flag_count > 0 if flagged else Demo.flag_count == 0)
    if flag:
        # flag names are [a-z_]; the quoted name appears in the JSON only as a flag's name
        q = q.where(Demo.flag_count > 0, cast(Demo.quality, String).like(f'%"{flag}"%'))
    total = db.scalar(select(func.count()).select_from(q.subquery()))
    col = SORTS[sort]
    q = q.order_by(col.asc() if order == "asc" else col.desc(), Demo.id.desc())
    q = q.options(selectinload(Demo.owner), selectinload(Demo.reviews))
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
    """Accept or discard (a discard needs a reason); kept in the audit trail with the demo's flags."""
    demo = visible_demo(db, user, demo_id)
    try:
        return record_verdict(db, demo, user, body.verdict, body.reason, body.comment, body.seconds)
    except ReviewConflict as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e
    except ValueError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e


@router.post("/{demo_id}/reviews/undo", response_model=ReviewOut)
def undo_review(demo_id: int, user: AnnotatorUser, db: SessionDep) -> Review:
    """Undo one's own latest verdict on this demo; the demo returns to its previous state."""
    try:
        return undo_last(db, visible_demo(db, user, demo_id), user)
    except ReviewConflict as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e


@router.get("/{demo_id}/timeline")
def get_timeline(demo_id: int, user: CurrentUser, db: SessionDep, settings: SettingsDep) -> dict:
    """Per sampled frame: pose, action, gripper state, image statistics and flags (for the demo page)."""
    demo = visible_demo(db, user, demo_id)
    try:
        return load_timeline(get_blob_store(settings.storage_dir), demo.id, demo.quality.get("flags")).to_json()
    except TimelineMissing as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Demo {demo_id} has not been reconstructed yet") from e


@router.post(
    "",
    response_model=DemoDetail,
    status_code=status.HTTP_201_CREATED,
    responses={200: {"model": DemoDetail, "description": "The same video was already uploaded"}},
)
def upload_demo(
    response: Response,
    user: CurrentUser,
    db: SessionDep,
    settings: SettingsDep,
    file: Annotated[UploadFile, File(description="The video")],
    task: Annotated[Task, Form()],
    scene: Annotated[str, Form(max_length=200)] = "",
    objects: Annotated[str, Form(max_length=2000, description="comma-separated")] = "",
    notes: Annotated[str, Form(max_length=5000)] = "",
    device: Annotated[str | None, Form(max_length=100)] = None,
) -> Demo:
    """A plain multipart upload for small files and scripts (large files: use tus, /api/uploads).

    The same bytes uploaded twice return the existing demo (200). A file that cannot be a
    demonstration is kept as a rejected demo with the reason (422 says why). A plain ``def``: FastAPI
    runs it on its thread pool, so copying, hashing and probing the file never block the event loop.
    """
    settings.upload_dir.mkdir(parents=True, exist_ok=True)
    part = settings.upload_dir / f"multipart-{uuid.uuid4().hex}.part"
    with open(part, "wb") as out:
        while chunk := file.file.read(1 << 20):
            out.write(chunk)
    fields = DemoFields(
        task=task,
        scene=scene,
        objects=[o.strip() for o in objects.split(",") if o.strip()],
        notes=notes,
        filename=file.filename or "video",
        content_type=file.content_type or "",
        device=device,
    )
    try:
        demo, created = complete(db, settings, user, part, fields)
    except UploadError as e:
        part.unlink(missing_ok=True)
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    if demo.status == DemoStatus.rejected:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, f"{demo.failure_reason} (kept as rejected demo {demo.id})"
        )
    if not created:
        response.status_code = status.HTTP_200_OK
    elif demo.status == DemoStatus.processing:
        try:
            start_pipeline(db, demo)
        except BrokerUnavailable:
            pass  # the demo records it; an admin retries
    return demo


@router.post("/{demo_id}/retry", response_model=DemoDetail)
def retry_demo(demo_id: int, admin: AdminUser, db: SessionDep) -> Demo:
    """Run the failed (or interrupted) stages again, keeping what is done."""
    demo = visible_demo(db, admin, demo_id)
    if demo.status == DemoStatus.rejected or demo.original_key is None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Demo {demo_id} was rejected at upload; there is nothing to run")
    if demo.status not in (DemoStatus.failed, DemoStatus.processing):
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"Demo {demo_id} is {demo.status.value}; only failed or stuck demos are retried"
        )
    try:
        retry_pipeline(db, demo)
    except BrokerUnavailable as e:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e
    db.refresh(demo)
    return demo


ARTIFACTS = {
    "trajectory.txt": "text/plain",
    "actions.csv": "text/csv",
    "quality.json": "application/json",
    "reconstruction.json": "application/json",
    "frames.json": "application/json",
    "probe.json": "application/json",
    "points.npz": "application/octet-stream",
    "gripper.json": "application/json",
}


@router.get("/{demo_id}/artifacts/{name:path}")
def get_artifact(demo_id: int, name: str, user: CurrentUser, db: SessionDep, settings: SettingsDep) -> Response:
    """A file the pipeline made for this demo: trajectory.txt, actions.csv, quality.json, frames/…"""
    demo = visible_demo(db, user, demo_id)
    allowed = name in ARTIFACTS or (name.startswith(("frames/full/", "frames/small/")) and name.endswith(".jpg"))
    if not allowed or ".." in name.split("/"):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No artifact {name!r}")
    store = get_blob_store(settings.storage_dir)
    try:
        data = store.read_bytes(derived_key(demo.id, *name.split("/")))
    except (BlobNotFound, StorageError) as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Demo {demo_id} has no {name} yet") from e
    return Response(data, media_type=ARTIFACTS.get(name, "image/jpeg"))


class StoredFile(BaseModel):
    path: str  # under the demo's folder: original/video.mp4, derived/actions.csv, derived/frames/…
    size: int
    url: str


class DemoFiles(BaseModel):
    demo_id: int
    filename: str  # as uploaded; the original is downloaded under this name
    total_bytes: int
    files: list[StoredFile]


@router.get("/{demo_id}/files", response_model=DemoFiles)
def list_files(demo_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> DemoFiles:
    """Every blob stored for the demo: its original as uploaded and what the pipeline derived."""
    demo = visible_demo(db, admin, demo_id)
    store = get_blob_store(settings.storage_dir)
    prefix = demo_prefix(demo.id) + "/"
    files = []
    for key in store.list(prefix):
        path = key.removeprefix(prefix)
        files.append(StoredFile(path=path, size=store.size(key), url=f"/api/demos/{demo.id}/files/{path}"))
    return DemoFiles(demo_id=demo.id, filename=demo.filename, total_bytes=sum(f.size for f in files), files=files)


@router.get("/{demo_id}/files/{path:path}", response_class=Response)
def download_file(demo_id: int, path: str, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> Response:
    """One stored file as an attachment; the original keeps the name it was uploaded with."""
    demo = visible_demo(db, admin, demo_id)
    store = get_blob_store(settings.storage_dir)
    key = f"{demo_prefix(demo.id)}/{path}"
    try:
        found = store.exists(key)
    except StorageError:
        found = False  # a path no blob can have ("..", "//", NUL)
    if not found:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Demo {demo_id} has no file {path!r}")
    is_original = key == demo.original_key
    name = (demo.filename or path.rsplit("/", 1)[-1]) if is_original else path.rsplit("/", 1)[-1]
    media = (demo.content_type if is_original and demo.content_type.startswith("video/") else None) or (
        mimetypes.guess_type(name)[0] or "application/octet-stream"
    )
    if isinstance(store, LocalBlobStore):  # from disk, with byte ranges: originals can be gigabytes
        return FileResponse(store.path(key), media_type=media, filename=name)
    disposition = f"attachment; filename*=utf-8''{quote(name)}"
    return StreamingResponse(store.open(key), media_type=media, headers={"Content-Disposition": disposition})
