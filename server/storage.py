"""One blob-store interface; a local-directory backend.

Keys are ``/``-separated paths. A demo's blobs live under ``demos/<id>/``: its original under
``demos/<id>/original/`` (written once, never changed), everything derived from it elsewhere under
the same prefix, so deleting or moving a demo is one prefix.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import shutil
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

CHUNK = 1024 * 1024


class StorageError(Exception):
    pass


class BlobExists(StorageError):
    """Raised when writing an immutable key that is already stored."""


class BlobNotFound(StorageError, FileNotFoundError):
    pass


def demo_prefix(demo_id: int) -> str:
    return f"demos/{demo_id}"


def original_key(demo_id: int, filename: str) -> str:
    suffix = Path(filename).suffix.lower()[:10] or ".bin"
    return f"{demo_prefix(demo_id)}/original/video{suffix}"


def derived_key(demo_id: int, *parts: str) -> str:
    return "/".join([demo_prefix(demo_id), "derived", *parts])


class BlobStore(ABC):
    @abstractmethod
    def put(self, key: str, data: BinaryIO | bytes, *, immutable: bool = False) -> str:
        """Store ``data`` under ``key`` atomically; return its SHA-256.

        With ``immutable`` the key must not exist yet and is never overwritten afterwards.
        """

    @abstractmethod
    def open(self, key: str) -> BinaryIO: ...

    @abstractmethod
    def exists(self, key: str) -> bool: ...

    @abstractmethod
    def size(self, key: str) -> int: ...

    @abstractmethod
    def delete(self, key: str) -> None: ...

    @abstractmethod
    def list(self, prefix: str) -> Iterator[str]: ...

    @abstractmethod
    def check(self) -> None:
        """Raise if the store cannot be written and read back (for health checks)."""

    def read_bytes(self, key: str) -> bytes:
        with self.open(key) as f:
            return f.read()


MAX_KEY_PART = 255  # one file name on common filesystems


def _validate_key(key: str) -> str:
    parts = key.split("/")
    if (
        not key
        or key.startswith("/")
        or len(key) > 1024
        or "\x00" in key
        or "\\" in key
        or any(p in ("", ".", "..") or len(p.encode()) > MAX_KEY_PART for p in parts)
    ):
        raise StorageError(f"invalid blob key {key[:100]!r}")
    return key


class LocalBlobStore(BlobStore):
    """Blobs as files under one root directory. Immutable blobs are made read-only."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        """The file behind ``key`` (workers read local blobs in place, e.g. for PyAV)."""
        return self.root / _validate_key(key)

    def _immutable_marker(self, key: str) -> Path:
        p = self.path(key)
        return p.with_name(p.name + ".immutable")

    def put(self, key: str, data: BinaryIO | bytes, *, immutable: bool = False) -> str:
        dest = self.path(key)
        if self._immutable_marker(key).exists() or (immutable and dest.exists()):
            raise BlobExists(f"{key} is immutable and already stored")
        dest.parent.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha256()
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as out:
                if isinstance(data, bytes | bytearray | memoryview):
                    digest.update(data)
                    out.write(data)
                else:
                    while chunk := data.read(CHUNK):
                        digest.update(chunk)
                        out.write(chunk)
                out.flush()
                os.fsync(out.fileno())
            if immutable:
                os.chmod(tmp, 0o400)
                # link() fails if the destination exists, so two writers cannot both win.
                try:
                    os.link(tmp, dest)
                except FileExistsError as e:
                    raise BlobExists(f"{key} is immutable and already stored") from e
                self._immutable_marker(key).touch()
            else:
                os.replace(tmp, dest)
                tmp = ""
        finally:
            if tmp and os.path.exists(tmp):
                os.unlink(tmp)
        return digest.hexdigest()

    def adopt(self, key: str, source: Path, *, immutable: bool = False) -> None:
        """Move an already-written local file (e.g. a finished upload) into the store."""
        dest = self.path(key)
        if self._immutable_marker(key).exists() or (immutable and dest.exists()):
            raise BlobExists(f"{key} is immutable and already stored")
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(source), dest)
        if immutable:
            os.chmod(dest, 0o400)
            self._immutable_marker(key).touch()

    def open(self, key: str) -> BinaryIO:
        try:
            return open(self.path(key), "rb")
        except FileNotFoundError as e:
            raise BlobNotFound(key) from e

    def exists(self, key: str) -> bool:
        return self.path(key).is_file()

    def size(self, key: str) -> int:
        try:
            return self.path(key).stat().st_size
        except FileNotFoundError as e:
            raise BlobNotFound(key) from e

    def delete(self, key: str) -> None:
        if self._immutable_marker(key).exists():
            raise StorageError(f"{key} is immutable and cannot be deleted")
        self.path(key).unlink(missing_ok=True)

    def list(self, prefix: str) -> Iterator[str]:
        base = self.root / _validate_key(prefix.rstrip("/")) if prefix else self.root
        if not base.exists():
            return
        for p in sorted(base.rglob("*")):
            if p.is_file() and not p.name.startswith(".tmp-") and not p.name.endswith(".immutable"):
                yield p.relative_to(self.root).as_posix()

    def check(self) -> None:
        # A probe file of its own per call: concurrent health checks must not read each other's
        # half-written probe (one shared file gave false failures under load).
        token = secrets.token_bytes(16)
        fd, probe = tempfile.mkstemp(dir=self.root, prefix=".tmp-health-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(token)
            with open(probe, "rb") as f:
                if f.read() != token:
                    raise StorageError("storage read back different bytes")
        finally:
            os.unlink(probe)


def get_blob_store(storage_dir: Path | str | None = None) -> BlobStore:
    if storage_dir is None:
        from server.settings import get_settings

        storage_dir = get_settings().storage_dir
    return LocalBlobStore(storage_dir)
