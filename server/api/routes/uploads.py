"""The tus 1.0.0 resumable upload protocol: creation (with upload), offsets, termination, checksum.

Interoperable with standard clients (tus-js-client on the page, tuspy in tests). Send the demo's
fields as Upload-Metadata: ``filename``, ``filetype``, ``task`` (push|stack), ``scene``,
``objects`` (comma-separated), ``notes``, ``device``. Authenticate like any API call.
"""

from __future__ import annotations

import base64
import hashlib
import os
import time
import uuid
from datetime import UTC, timedelta
from email.utils import format_datetime
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Request, Response, status
from sqlalchemy import func, or_, select, update
from starlette.concurrency import run_in_threadpool

from server.api.deps import CurrentUser, SessionDep, SettingsDep
from server.api.schemas import UploadOut
from server.models import Upload, UploadStatus, utcnow
from server.queue import BrokerUnavailable, start_pipeline
from server.settings import get_settings
from server.uploads import UploadError, complete, demo_fields, find_device, parse_tus_metadata

router = APIRouter(prefix="/api/uploads", tags=["uploads"])

TUS_VERSION = "1.0.0"
EXTENSIONS = "creation,creation-with-upload,termination,checksum,expiration"
CHECKSUMS = {"sha1": hashlib.sha1, "sha256": hashlib.sha256, "md5": hashlib.md5}
OCTETS = "application/offset+octet-stream"
LEASE = timedelta(seconds=120)  # a PATCH that sends nothing for this long loses the upload to a retry
RENEW_S = 30.0
WRITE_BUFFER = 1 << 20


def _tus_headers(extra: dict[str, str] | None = None) -> dict[str, str]:
    return {"Tus-Resumable": TUS_VERSION, "Cache-Control": "no-store", **(extra or {})}


def _require_tus(version: str | None) -> None:
    if version != TUS_VERSION:
        raise HTTPException(
            status.HTTP_412_PRECONDITION_FAILED,
            f"Send Tus-Resumable: {TUS_VERSION}",
            headers={"Tus-Version": TUS_VERSION},
        )


def _own_upload(db, user, upload_id: str) -> Upload:
    up = db.get(Upload, upload_id[:64])
    if up is None or up.owner_id != user.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No upload {upload_id[:64]} of yours", headers=_tus_headers())
    if up.status == UploadStatus.terminated:
        raise HTTPException(status.HTTP_410_GONE, f"Upload {up.id} was terminated", headers=_tus_headers())
    if up.status == UploadStatus.receiving and up.updated_at < utcnow() - _expiry(get_settings()):
        raise HTTPException(
            status.HTTP_410_GONE, f"Upload {up.id} expired unfinished; start it again", headers=_tus_headers()
        )
    return up


def _expiry(settings) -> timedelta:
    return timedelta(hours=settings.upload_expiry_hours)


def _parse_offset(value: str | None, name: str) -> int | None:
    """ASCII digits only (``"²".isdigit()`` is true) and within a 64-bit column."""
    if value is None or not value.isascii() or not value.isdigit() or len(value) > 19:
        return None
    n = int(value)
    return n if n < 2**63 else None


@router.options("", status_code=204)
def tus_options(settings: SettingsDep) -> Response:
    return Response(
        status_code=204,
        headers=_tus_headers(
            {
                "Tus-Version": TUS_VERSION,
                "Tus-Extension": EXTENSIONS,
                "Tus-Max-Size": str(settings.max_upload_bytes),
                "Tus-Checksum-Algorithm": ",".join(CHECKSUMS),
            }
        ),
    )


def _claim(db, user, upload_id: str, offset: int | None) -> tuple[Upload, str]:
    """Take the upload's lease for one PATCH, atomically on any database (a conditional UPDATE,
    not a row lock held while the body streams): a second PATCH meanwhile gets 409."""
    up = _own_upload(db, user, upload_id)
    if up.status == UploadStatus.complete:
        raise HTTPException(409, f"Upload {up.id} is already complete", headers=_upload_headers(up))
    if offset is None or offset != up.offset:
        raise HTTPException(409, f"Upload-Offset must be the current offset, {up.offset}", headers=_upload_headers(up))
    lease, now = uuid.uuid4().hex, utcnow()
    taken = db.execute(
        update(Upload)
        .where(
            Upload.id == up.id,
            Upload.status == UploadStatus.receiving,
            Upload.offset == offset,
            or_(Upload.lease_until.is_(None), Upload.lease_until < now),
        )
        .values(lease_id=lease, lease_until=now + LEASE, updated_at=now)
    ).rowcount
    db.commit()
    if not taken:
        db.refresh(up)
        raise HTTPException(
            409,
            f"Another request is sending upload {up.id} now; resume from its offset when it ends (HEAD)",
            headers={**_upload_headers(up), "Retry-After": "5"},
        )
    db.refresh(up)
    db.commit()  # end the read: no connection stays checked out while the body streams
    return up, lease


def _renew(db, upload_id: str, lease: str) -> bool:
    held = db.execute(
        update(Upload)
        .where(Upload.id == upload_id, Upload.lease_id == lease)
        .values(lease_until=utcnow() + LEASE, updated_at=utcnow())
    ).rowcount
    db.commit()
    return bool(held)


def _release(db, upload_id: str, lease: str) -> None:
    db.rollback()
    db.execute(
        update(Upload).where(Upload.id == upload_id, Upload.lease_id == lease).values(lease_id=None, lease_until=None)
    )
    db.commit()


async def _append(request: Request, db, up: Upload, lease: str, path, checksum: str | None) -> None:
    """Append the request body at the upload's offset.

    Without a checksum, whatever arrived before a dropped connection is kept, so the client
    resumes from there. With one, the chunk is all or nothing. Disk and database work runs on
    threads: the event loop only moves bytes.
    """
    digest = None
    if checksum:
        algo, _, b64 = checksum.partition(" ")
        if algo not in CHECKSUMS:
            raise HTTPException(400, f"Unsupported checksum algorithm {algo!r}; use one of {', '.join(CHECKSUMS)}")
        digest = CHECKSUMS[algo]()
    remaining = up.length - up.offset
    written = 0
    renewed = time.monotonic()
    f = await run_in_threadpool(open, path, "r+b")
    try:
        f.seek(up.offset)
        pending: list[bytes] = []
        buffered = 0

        async def flush() -> None:
            nonlocal buffered
            data = b"".join(pending)
            pending.clear()
            buffered = 0
            await run_in_threadpool(f.write, data)

        try:
            async for chunk in request.stream():
                if written + len(chunk) > remaining:
                    pending.clear()
                    await run_in_threadpool(f.truncate, up.offset)
                    raise HTTPException(
                        413, f"The body runs past Upload-Length ({up.length} bytes)", headers=_tus_headers()
                    )
                if time.monotonic() - renewed > RENEW_S:
                    # quiet for a while: make sure no retry has taken over before writing more
                    if not await run_in_threadpool(_renew, db, up.id, lease):
                        pending.clear()
                        raise HTTPException(
                            409,
                            "This request lost its lease on the upload (it stalled too long)",
                            headers=_tus_headers(),
                        )
                    renewed = time.monotonic()
                pending.append(chunk)
                buffered += len(chunk)
                written += len(chunk)
                if digest is not None:
                    digest.update(chunk)
                if buffered >= WRITE_BUFFER:
                    await flush()
        finally:
            if pending:
                await flush()
            await run_in_threadpool(_sync, f)
    finally:
        await run_in_threadpool(f.close)
    if digest is not None and base64.b64encode(digest.digest()).decode() != b64:
        await run_in_threadpool(_truncate, path, up.offset)
        raise HTTPException(460, "Checksum mismatch: the chunk was discarded; send it again", headers=_tus_headers())


def _sync(f) -> None:
    f.flush()
    os.fsync(f.fileno())


def _truncate(path, size: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(size)


def _finish(db, settings, user, up: Upload, path) -> Upload:
    """After a body: record the offset (the file is the truth); on the last byte, the demo."""
    db.rollback()
    db.refresh(up)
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
            try:
                start_pipeline(db, demo)
            except BrokerUnavailable:
                pass  # queued: the sweeper sends it when the broker is back
    return up


async def _receive(request: Request, db, settings, user, up: Upload, lease: str, checksum: str | None) -> Upload:
    path = settings.upload_dir / f"{up.id}.part"
    try:
        try:
            await _append(request, db, up, lease, path, checksum)
        finally:
            # the file is the truth: a connection cut mid-body keeps what arrived
            up = await run_in_threadpool(_finish, db, settings, user, up, path)
    finally:
        await run_in_threadpool(_release, db, up.id, lease)
    return up


def _upload_headers(up: Upload) -> dict[str, str]:
    h = {"Upload-Offset": str(up.offset), "Upload-Length": str(up.length)}
    if up.demo_id is not None:
        h["X-Demo-Id"] = str(up.demo_id)
    if up.status == UploadStatus.receiving and up.updated_at is not None:
        expires = (up.updated_at + _expiry(get_settings())).astimezone(UTC)
        h["Upload-Expires"] = format_datetime(expires, usegmt=True)
    return _tus_headers(h)


def _create(db, settings, user, length: int, meta: dict) -> Upload:
    try:
        find_device(db, demo_fields(meta).device)  # refuse an unknown device now, not after gigabytes
    except UploadError as e:
        raise HTTPException(400, str(e), headers=_tus_headers()) from e
    cutoff = utcnow() - _expiry(settings)
    n_open, reserved = db.execute(
        select(func.count(Upload.id), func.coalesce(func.sum(Upload.length - Upload.offset), 0)).where(
            Upload.owner_id == user.id, Upload.status == UploadStatus.receiving, Upload.updated_at >= cutoff
        )
    ).one()
    if n_open >= settings.max_open_uploads:
        raise HTTPException(
            429,
            f"You have {n_open} unfinished uploads; finish or cancel one first (at most {settings.max_open_uploads})",
            headers={**_tus_headers(), "Retry-After": "60"},
        )
    if reserved + length > settings.max_open_upload_bytes:
        raise HTTPException(
            429,
            f"Your unfinished uploads would reserve {reserved + length} bytes; the limit is "
            f"{settings.max_open_upload_bytes}: finish or cancel one first",
            headers={**_tus_headers(), "Retry-After": "60"},
        )
    up = Upload(id=uuid.uuid4().hex, owner_id=user.id, length=length, meta=meta)
    db.add(up)
    settings.upload_dir.mkdir(parents=True, exist_ok=True)
    (settings.upload_dir / f"{up.id}.part").touch()
    db.commit()
    return up


@router.post("", status_code=201)
async def tus_create(
    request: Request,
    user: CurrentUser,
    db: SessionDep,
    settings: SettingsDep,
    tus_resumable: Annotated[str | None, Header()] = None,
    upload_length: Annotated[str | None, Header()] = None,
    upload_metadata: Annotated[str, Header()] = "",
    upload_checksum: Annotated[str | None, Header()] = None,
    content_type: Annotated[str | None, Header()] = None,
) -> Response:
    """Create an upload (tus creation); a body with it is the first chunk (creation-with-upload)."""
    _require_tus(tus_resumable)
    length = _parse_offset(upload_length, "Upload-Length")
    if length is None:
        raise HTTPException(400, "Send Upload-Length: the file size in bytes", headers=_tus_headers())
    if length == 0:
        raise HTTPException(422, "The file is empty", headers=_tus_headers())
    if length > settings.max_upload_bytes:
        raise HTTPException(
            413, f"The file is {length} bytes; the limit is {settings.max_upload_bytes}", headers=_tus_headers()
        )
    try:
        meta = parse_tus_metadata(upload_metadata)
        demo_fields(meta)  # refuse bad metadata now, not after gigabytes
    except UploadError as e:
        raise HTTPException(400, str(e), headers=_tus_headers()) from e
    up = await run_in_threadpool(_create, db, settings, user, length, meta)
    location = f"/api/uploads/{up.id}"
    if content_type == OCTETS:
        up, lease = await run_in_threadpool(_claim, db, user, up.id, 0)
        up = await _receive(request, db, settings, user, up, lease, upload_checksum)
    return Response(status_code=201, headers={**_upload_headers(up), "Location": location})


@router.head("/{upload_id}")
def tus_head(
    upload_id: str, user: CurrentUser, db: SessionDep, tus_resumable: Annotated[str | None, Header()] = None
) -> Response:
    _require_tus(tus_resumable)
    up = _own_upload(db, user, upload_id)
    return Response(status_code=200, headers=_upload_headers(up))


@router.patch("/{upload_id}", status_code=204)
async def tus_patch(
    upload_id: str,
    request: Request,
    user: CurrentUser,
    db: SessionDep,
    settings: SettingsDep,
    tus_resumable: Annotated[str | None, Header()] = None,
    upload_offset: Annotated[str | None, Header()] = None,
    upload_checksum: Annotated[str | None, Header()] = None,
    content_type: Annotated[str | None, Header()] = None,
) -> Response:
    _require_tus(tus_resumable)
    if content_type != OCTETS:
        raise HTTPException(415, f"PATCH bodies must be Content-Type: {OCTETS}", headers=_tus_headers())
    up, lease = await run_in_threadpool(_claim, db, user, upload_id, _parse_offset(upload_offset, "Upload-Offset"))
    up = await _receive(request, db, settings, user, up, lease, upload_checksum)
    return Response(status_code=204, headers=_upload_headers(up))


@router.delete("/{upload_id}", status_code=204)
def tus_terminate(
    upload_id: str,
    user: CurrentUser,
    db: SessionDep,
    settings: SettingsDep,
    tus_resumable: Annotated[str | None, Header()] = None,
) -> Response:
    _require_tus(tus_resumable)
    up = _own_upload(db, user, upload_id)
    if up.status == UploadStatus.complete:
        raise HTTPException(409, f"Upload {upload_id} is complete; its demo stays", headers=_upload_headers(up))
    if up.lease_until is not None and up.lease_until > utcnow():
        raise HTTPException(
            409, f"Upload {up.id} is being sent now; cancel that request first", headers=_upload_headers(up)
        )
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
