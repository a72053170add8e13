"""The tus 1.0.0 resumable upload protocol: creation (with upload), offsets, termination, checksum.

Interoperable with standard clients (tus-js-client on the page, tuspy in tests). Send the demo's
fields as Upload-Metadata: ``filename``, ``filetype``, ``task`` (push|stack), ``scene``,
``objects`` (comma-separated), ``notes``, ``device``. Authenticate like any API call.
"""

from __future__ import annotations

import base64
import hashlib
import os
import uuid
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Request, Response, status
from sqlalchemy import select

from server.api.deps import CurrentUser, SessionDep, SettingsDep
from server.api.schemas import UploadOut
from server.models import Upload, UploadStatus, utcnow
from server.queue import start_pipeline
from server.uploads import UploadError, complete, demo_fields, parse_tus_metadata

router = APIRouter(prefix="/api/uploads", tags=["uploads"])

TUS_VERSION = "1.0.0"
EXTENSIONS = "creation,creation-with-upload,termination,checksum"
CHECKSUMS = {"sha1": hashlib.sha1, "sha256": hashlib.sha256, "md5": hashlib.md5}
OCTETS = "application/offset+octet-stream"


def _tus_headers(extra: dict[str, str] | None = None) -> dict[str, str]:
    return {"Tus-Resumable": TUS_VERSION, "Cache-Control": "no-store", **(extra or {})}


def _require_tus(version: str | None) -> None:
    if version != TUS_VERSION:
        raise HTTPException(status.HTTP_412_PRECONDITION_FAILED, f"Send Tus-Resumable: {TUS_VERSION}",
                            headers={"Tus-Version": TUS_VERSION})


def _own_upload(db, user, upload_id: str, lock: bool = False) -> Upload:
    q = select(Upload).where(Upload.id == upload_id)
    if lock:
        q = q.with_for_update()
    up = db.execute(q).scalar_one_or_none()
    if up is None or up.owner_id != user.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No upload {upload_id} of yours", headers=_tus_headers())
    if up.status == UploadStatus.terminated:
        raise HTTPException(status.HTTP_410_GONE, f"Upload {upload_id} was terminated", headers=_tus_headers())
    return up


@router.options("", status_code=204)
def tus_options(settings: SettingsDep) -> Response:
    return Response(status_code=204, headers=_tus_headers({
        "Tus-Version": TUS_VERSION, "Tus-Extension": EXTENSIONS, "Tus-Max-Size": str(settings.max_upload_bytes),
        "Tus-Checksum-Algorithm": ",".join(CHECKSUMS),
    }))


async def _append(request: Request, up: Upload, path, checksum: str | None) -> None:
    """Append the request body at the upload's offset.

    Without a checksum, whatever arrived before a dropped connection is kept, so the client
    resumes from there. With one, the chunk is all or nothing.
    """
    digest = None
    if checksum:
        algo, _, b64 = checksum.partition(" ")
        if algo not in CHECKSUMS:
            raise HTTPException(400, f"Unsupported checksum algorithm {algo!r}; use one of {', '.join(CHECKSUMS)}")
        digest = CHECKSUMS[algo]()
    remaining = up.length - up.offset
    written = 0
    with open(path, "r+b") as f:
        f.seek(up.offset)
        try:
            async for chunk in request.stream():
                if written + len(chunk) > remaining:
                    f.truncate(up.offset)
                    raise HTTPException(413, f"The body runs past Upload-Length ({up.length} bytes)",
                                        headers=_tus_headers())
                f.write(chunk)
                written += len(chunk)
                if digest is not None:
                    digest.update(chunk)
        finally:
            f.flush()
            os.fsync(f.fileno())
    if digest is not None and base64.b64encode(digest.digest()).decode() != b64:
        with open(path, "r+b") as f:
            f.truncate(up.offset)
        raise HTTPException(460, "Checksum mismatch: the chunk was discarded; send it again",
                            headers=_tus_headers())


async def _receive(request: Request, db, settings, user, up: Upload, checksum: str | None) -> Upload:
    path = settings.upload_dir / f"{up.id}.part"
    try:
        await _append(request, up, path, checksum)
    finally:
        # the file is the truth: a connection cut mid-body keeps what arrived
        up.offset = min(up.length, path.stat().st_size)
        db.commit()
    if up.offset == up.length and up.status == UploadStatus.receiving:
        try:
            demo, created = complete(db, settings, user, path, demo_fields(up.meta))
        except UploadError as e:
            up.status = UploadStatus.terminated
            db.commit()
            raise HTTPException(422, str(e), headers=_tus_headers()) from e
        up.status = UploadStatus.complete
        up.completed_at = utcnow()
        up.demo_id = demo.id
        db.commit()
        if created and demo.status.value == "processing":
            start_pipeline(db, demo)
    return up


def _upload_headers(up: Upload) -> dict[str, str]:
    h = {"Upload-Offset": str(up.offset), "Upload-Length": str(up.length)}
    if up.demo_id is not None:
        h["X-Demo-Id"] = str(up.demo_id)
    return _tus_headers(h)


@router.post("", status_code=201)
async def tus_create(
    request: Request, user: CurrentUser, db: SessionDep, settings: SettingsDep,
    tus_resumable: Annotated[str | None, Header()] = None,
    upload_length: Annotated[str | None, Header()] = None,
    upload_metadata: Annotated[str, Header()] = "",
    upload_checksum: Annotated[str | None, Header()] = None,
    content_type: Annotated[str | None, Header()] = None,
) -> Response:
    """Create an upload (tus creation); a body with it is the first chunk (creation-with-upload)."""
    _require_tus(tus_resumable)
    try:
        length = int(upload_length) if upload_length is not None else None
    except ValueError:
        length = None
    if length is None or length < 0:
        raise HTTPException(400, "Send Upload-Length: the file size in bytes", headers=_tus_headers())
    if length == 0:
        raise HTTPException(422, "The file is empty", headers=_tus_headers())
    if length > settings.max_upload_bytes:
        raise HTTPException(413, f"The file is {length} bytes; the limit is {settings.max_upload_bytes}",
                            headers=_tus_headers())
    try:
        meta = parse_tus_metadata(upload_metadata)
        demo_fields(meta)  # refuse bad metadata now, not after gigabytes
    except UploadError as e:
        raise HTTPException(400, str(e), headers=_tus_headers()) from e
    up = Upload(id=uuid.uuid4().hex, owner_id=user.id, length=length, meta=meta)
    db.add(up)
    settings.upload_dir.mkdir(parents=True, exist_ok=True)
    (settings.upload_dir / f"{up.id}.part").touch()
    db.commit()
    location = f"/api/uploads/{up.id}"
    if content_type == OCTETS:
        up = await _receive(request, db, settings, user, up, upload_checksum)
    return Response(status_code=201, headers={**_upload_headers(up), "Location": location})


@router.head("/{upload_id}")
def tus_head(upload_id: str, user: CurrentUser, db: SessionDep,
             tus_resumable: Annotated[str | None, Header()] = None) -> Response:
    _require_tus(tus_resumable)
    up = _own_upload(db, user, upload_id)
    return Response(status_code=200, headers=_upload_headers(up))


@router.patch("/{upload_id}", status_code=204)
async def tus_patch(
    upload_id: str, request: Request, user: CurrentUser, db: SessionDep, settings: SettingsDep,
    tus_resumable: Annotated[str | None, Header()] = None,
    upload_offset: Annotated[str | None, Header()] = None,
    upload_checksum: Annotated[str | None, Header()] = None,
    content_type: Annotated[str | None, Header()] = None,
) -> Response:
    _require_tus(tus_resumable)
    if content_type != OCTETS:
        raise HTTPException(415, f"PATCH bodies must be Content-Type: {OCTETS}", headers=_tus_headers())
    up = _own_upload(db, user, upload_id, lock=True)
    if up.status == UploadStatus.complete:
        raise HTTPException(409, f"Upload {upload_id} is already complete", headers=_upload_headers(up))
    if upload_offset is None or not upload_offset.isdigit() or int(upload_offset) != up.offset:
        raise HTTPException(409, f"Upload-Offset must be the current offset, {up.offset}", headers=_upload_headers(up))
    up = await _receive(request, db, settings, user, up, upload_checksum)
    return Response(status_code=204, headers=_upload_headers(up))


@router.delete("/{upload_id}", status_code=204)
def tus_terminate(upload_id: str, user: CurrentUser, db: SessionDep, settings: SettingsDep,
                  tus_resumable: Annotated[str | None, Header()] = None) -> Response:
    _require_tus(tus_resumable)
    up = _own_upload(db, user, upload_id, lock=True)
    if up.status == UploadStatus.complete:
        raise HTTPException(409, f"Upload {upload_id} is complete; its demo stays", headers=_upload_headers(up))
    up.status = UploadStatus.terminated
    (settings.upload_dir / f"{up.id}.part").unlink(missing_ok=True)
    db.commit()
    return Response(status_code=204, headers=_tus_headers())


@router.get("/{upload_id}", response_model=UploadOut)
def get_upload(upload_id: str, user: CurrentUser, db: SessionDep) -> Upload:
    """The upload's state as JSON (for pages that resume)."""
    return _own_upload(db, user, upload_id)


@router.get("", response_model=list[UploadOut])
def list_uploads(user: CurrentUser, db: SessionDep) -> list[Upload]:
    q = select(Upload).where(Upload.owner_id == user.id).order_by(Upload.created_at.desc()).limit(100)
    return list(db.execute(q).scalars())
