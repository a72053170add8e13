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


def parse_tus_metadata(header: str) -> dict[str, str]:
    """``key base64value,key2 base64value2`` → dict (values may be absent)."""
    out: dict[str, str] = {}
    if not header.strip():
        return out
    for pair in header.split(","):
        parts = pair.strip().split(" ")
        if not parts[0] or len(parts) > 2:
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
        raise UploadError(f"The video is too short ({info.duration_s:.1f} s); a demonstration needs at least "
                          f"{settings.min_video_seconds:.0f} s")
    if info.duration_s > settings.max_video_seconds:
        raise UploadError(f"The video is too long ({info.duration_s:.0f} s); keep one demonstration under "
                          f"{settings.max_video_seconds:.0f} s")
    return info.to_json()


def complete(db: Session, settings: Settings, owner: User, data: Path, fields: DemoFields) -> tuple[Demo, bool]:
    """Turn finished bytes at ``data`` into a demo; returns ``(demo, created)``.

    ``data`` is consumed: moved into storage, or deleted when it duplicates or is rejected.
    """
    digest = sha256_file(data)
    existing = db.execute(select(Demo).where(Demo.sha256 == digest)).scalar_one_or_none()
    if existing is not None:
        data.unlink(missing_ok=True)
        return existing, False
    device = None
    if fields.device:
        device = db.execute(select(Device).where(Device.name == fields.device)).scalar_one_or_none()
        if device is None:
            data.unlink(missing_ok=True)
            raise UploadError(f"Unknown device {fields.device!r}; ask an admin to register it")
    demo = Demo(
        owner=owner, task=fields.task, scene=fields.scene, objects=fields.objects or [], notes=fields.notes,
        filename=fields.filename, content_type=fields.content_type, size_bytes=data.stat().st_size,
        sha256=digest, status=DemoStatus.uploaded, device=device,
    )
    db.add(demo)
    db.flush()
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
