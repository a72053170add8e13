"""Receiving videos: tus resumable uploads and plain multipart posts end the same way.

On completion the bytes are hashed (the same video twice is the same demo), probed with PyAV, and
either rejected with a reason a person can act on — the demo row stays as the record of the
attempt, nothing else is touched — or stored as the demo's immutable original and sent down the
pipeline.
"""

from __future__ import annotations

import base64
import hashlib
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.models import Demo, DemoStage, DemoStatus, Device, Task, User
from server.settings import Settings
from server.storage import LocalBlobStore, get_blob_store, original_key

PIPELINE_STAGES = ("probe", "frames", "reconstruct", "fingers", "actions", "quality")


class UploadError(ValueError):
    """Bad upload metadata or request; the message is shown to the person uploading."""


@dataclass
class DemoFields:
    task: Task
    scene: str = ""
    objects: list[str] | None = None
    notes: str = ""
    filename: str = "video"
    content_type: str = ""
    device: str | None = None


# C0 controls and DEL are refused in text fields (NUL cannot even be stored by PostgreSQL); notes
# may keep tabs and line breaks.
_CONTROL = {chr(c) for c in range(32)} | {"\x7f"}
_NOTES_OK = {"\t", "\n", "\r"}
MAX_METADATA_KEYS = 20


def _check_text(name: str, value: str, allow: set[str] = frozenset()) -> str:
    if any(ch in _CONTROL and ch not in allow for ch in value):
        raise UploadError(f"Metadata {name!r} holds control characters; send plain text")
    return value


def parse_tus_metadata(header: str) -> dict[str, str]:
    """``key base64value,key2 base64value2`` → dict (values may be absent)."""
    out: dict[str, str] = {}
    if not header.strip():
        return out
    pairs = header.split(",")
    if len(pairs) > MAX_METADATA_KEYS:
        raise UploadError(f"Upload-Metadata has more than {MAX_METADATA_KEYS} keys")
    for pair in pairs:
        parts = pair.strip().split(" ")
        if not parts[0] or len(parts) > 2 or not parts[0].isascii() or not parts[0].isprintable():
            raise UploadError("Upload-Metadata must be 'key base64value' pairs separated by commas")
        try:
            out[parts[0]] = base64.b64decode(parts[1], validate=True).decode("utf-8") if len(parts) == 2 else ""
        except Exception as e:
            raise UploadError(f"Upload-Metadata value for {parts[0]!r} is not valid base64 UTF-8") from e
    return out


def demo_fields(meta: dict[str, str]) -> DemoFields:
    task = (meta.get("task") or "").strip()
    if task not in {t.value for t in Task}:
        raise UploadError("Say which task this demonstrates: metadata 'task' must be 'push' or 'stack'")
    for key, value in meta.items():
        _check_text(key, value, _NOTES_OK if key == "notes" else frozenset())
    objects = [o.strip() for o in (meta.get("objects") or "").split(",") if o.strip()]
    return DemoFields(
        task=Task(task),
        scene=(meta.get("scene") or "")[:200],
        objects=objects[:50],
        notes=(meta.get("notes") or "")[:5000],
        filename=(meta.get("filename") or meta.get("name") or "video")[:255],
        content_type=(meta.get("filetype") or meta.get("type") or "")[:100],
        device=(meta.get("device") or None),
    )


def check_fields(fields: DemoFields) -> None:
    """Text fields a person typed (multipart form or tus metadata) must be storable text."""
    for name in ("scene", "notes", "filename", "content_type", "device"):
        _check_text(name, getattr(fields, name) or "", _NOTES_OK if name == "notes" else frozenset())
    for o in fields.objects or []:
        _check_text("objects", o)


def find_device(db: Session, name: str | None) -> Device | None:
    """The registered device called ``name`` (None for none); UploadError if there is no such device."""
    if not name:
        return None
    device = db.execute(select(Device).where(Device.name == name[:100])).scalar_one_or_none()
    if device is None:
        raise UploadError(f"Unknown device {name!r}; ask an admin to register it")
    return device


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def check_video(path: Path, settings: Settings) -> dict:
    """Probe; raise UploadError saying why this cannot be a demonstration."""
    from core.video import VideoError, probe  # PyAV only: cheap enough for the API

    if path.stat().st_size == 0:
        raise UploadError("The file is empty")
    try:
        info = probe(path, decode_one=True)
    except VideoError as e:
        raise UploadError(f"This is not a video we can read ({e})") from e
    if info.codec not in settings.video_codecs:
        raise UploadError(f"Unsupported video codec {info.codec!r}; record H.264, HEVC, VP9 or AV1")
    if info.duration_s < settings.min_video_seconds:
        raise UploadError(
            f"The video is too short ({info.duration_s:.1f} s); a demonstration needs at least "
            f"{settings.min_video_seconds:.0f} s"
        )
    if info.duration_s > settings.max_video_seconds:
        raise UploadError(
            f"The video is too long ({info.duration_s:.0f} s); keep one demonstration under "
            f"{settings.max_video_seconds:.0f} s"
        )
    return info.to_json()


def complete(db: Session, settings: Settings, owner: User, data: Path, fields: DemoFields) -> tuple[Demo, bool]:
    """Turn finished bytes at ``data`` into a demo; returns ``(demo, created)``.

    ``data`` is consumed: moved into storage, or deleted when it duplicates or is rejected.
    """
    try:
        check_fields(fields)
        device = find_device(db, fields.device)
    except UploadError:
        data.unlink(missing_ok=True)
        raise
    digest = sha256_file(data)
    # De-duplication is per owner: another user's identical bytes never reveal their demo.
    existing = db.execute(select(Demo).where(Demo.owner_id == owner.id, Demo.sha256 == digest)).scalar_one_or_none()
    if existing is not None and existing.status != DemoStatus.rejected:
        data.unlink(missing_ok=True)
        return existing, False
    if existing is not None:
        # A rejected attempt stays on record but does not block a new one (the rules may have
        # changed, or the device is registered now): this upload is checked afresh.
        existing.sha256 = None
        db.flush()
    demo = Demo(
        owner=owner,
        task=fields.task,
        scene=fields.scene,
        objects=fields.objects or [],
        notes=fields.notes,
        filename=fields.filename,
        content_type=fields.content_type,
        size_bytes=data.stat().st_size,
        sha256=digest,
        status=DemoStatus.uploaded,
        device=device,
    )
    db.add(demo)
    try:
        db.flush()
    except IntegrityError:
        # the same owner finished the same bytes at the same moment (two tabs): one demo
        db.rollback()
        data.unlink(missing_ok=True)
        twin = db.execute(select(Demo).where(Demo.owner_id == owner.id, Demo.sha256 == digest)).scalar_one()
        return twin, False
    try:
        demo.video = check_video(data, settings)
    except UploadError as e:
        demo.status = DemoStatus.rejected
        demo.failure_reason = str(e)
        data.unlink(missing_ok=True)
        db.commit()
        return demo, True
    key = original_key(demo.id, fields.filename)
    store = get_blob_store(settings.storage_dir)
    if isinstance(store, LocalBlobStore):
        store.adopt(key, data, immutable=True)
    else:  # pragma: no cover - other backends stream the bytes
        with open(data, "rb") as f:
            store.put(key, f, immutable=True)
        data.unlink()
    demo.original_key = key
    demo.status = DemoStatus.processing
    for i, name in enumerate(PIPELINE_STAGES):
        db.add(DemoStage(demo=demo, name=name, position=i))
    db.commit()
    return demo, True


def expire_uploads(db: Session, settings: Settings) -> int:
    """Abandoned tus uploads (nothing received for ``upload_expiry_hours``): terminated, bytes freed."""
    from datetime import timedelta

    from server.models import Upload, UploadStatus, utcnow

    now = utcnow()
    cutoff = now - timedelta(hours=settings.upload_expiry_hours)
    q = select(Upload).where(Upload.status == UploadStatus.receiving, Upload.updated_at < cutoff)
    n = 0
    for up in db.execute(q.limit(500)).scalars():
        if up.lease_until is not None and up.lease_until > now:
            continue  # a request is sending it right now
        up.status = UploadStatus.terminated
        (settings.upload_dir / f"{up.id}.part").unlink(missing_ok=True)
        n += 1
    db.commit()
    return n
