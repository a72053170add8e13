"""Folders that appear whole: each writer builds in a staging folder of its own, then renames it.

Several processes may write the same folder at once (two training jobs fetching one dataset
version into the worker's cache, two episodes unpacking one policy). A staging folder with a
fixed name (``<dest>.partial``) would let the second writer delete the first one's half-written
files; here each writer gets a new one (``.<dest name>.<random>.partial``, beside ``dest`` so the
rename stays on one file system), removed when its block ends, whether or not it succeeded.

Example::

    >>> import tempfile
    >>> dest = Path(tempfile.mkdtemp()) / "v1"
    >>> with staging_folder(dest) as tmp:
    ...     _ = (tmp / "manifest.json").write_text("{}")
    ...     publish(tmp, dest)
    True
    >>> sorted(p.name for p in dest.iterdir())
    ['manifest.json']
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def staging_folder(dest: str | os.PathLike) -> Iterator[Path]:
    """A new, empty folder beside ``dest`` that no other writer uses; removed when the block ends
    (there is nothing left to remove once :func:`publish` has moved it)."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".partial", dir=dest.parent))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def publish(src: str | os.PathLike, dest: str | os.PathLike) -> bool:
    """Rename the finished folder ``src`` to ``dest`` in one step, so a reader sees all of it or none.

    An empty folder at ``dest`` is replaced. Returns False, leaving ``src`` where it is, when
    ``dest`` already holds something (another writer published first): the caller decides whether
    that copy will do (a cache) or is an error (an immutable folder written twice).
    """
    src, dest = Path(src), Path(dest)
    try:
        os.replace(src, dest)  # replaces an empty folder; refuses one with files in it
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST) or (dest.exists() and not dest.is_dir()):
            return False
        raise
    return True
