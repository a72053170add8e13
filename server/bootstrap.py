"""First start: the database schema and an admin who can log in."""

from __future__ import annotations

import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

import click
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.auth import create_user
from server.db import make_engine
from server.migrate import upgrade
from server.models import Role, User


@dataclass
class FirstAdmin:
    username: str
    password: str


def secure_data_dir(data_dir: Path) -> None:
    """The data directory holds password hashes, tokens' digests and every video: owner only.

    New files get mode 0600 (umask 077, inherited by the children of ``demoat up``); the directory
    and what an older version left readable are tightened to 0700 / 0600.
    """
    os.umask(0o077)
    data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    for root, dirs, files in os.walk(data_dir):
        for name in dirs:
            _tighten(Path(root) / name, 0o700)
        for name in files:
            _tighten(Path(root) / name, 0o600)
    _tighten(data_dir, 0o700)


def _tighten(path: Path, most: int) -> None:
    try:
        mode = stat.S_IMODE(path.lstat().st_mode)
        if not stat.S_ISLNK(path.lstat().st_mode) and mode & 0o077:
            os.chmod(path, mode & most)
    except OSError:
        pass  # not ours to change (a mounted volume): leave it


class DatabaseUnusable(click.ClickException):
    """The database URL cannot be used; the message says what to fix, in one line (the CLI prints
    it as ``Error: ...`` and exits 1, without a traceback)."""


def prepare_database(database_url: str, admin_password: str | None = None) -> FirstAdmin | None:
    """Migrate to the newest schema; create ``admin`` if there is no admin yet.

    Returns the new admin's credentials (to print once), or None when one already existed.
    Raises DatabaseUnusable (one line, no traceback) when the database cannot be reached.
    """
    from server.settings import get_settings

    settings = get_settings()
    if settings.is_embedded:
        secure_data_dir(settings.data_dir)
    try:
        upgrade(database_url)
    except Exception as e:
        raise DatabaseUnusable(describe_database_error(database_url, e)) from None
    engine = make_engine(database_url, pooled=False)
    try:
        with Session(engine) as db, db.begin():
            if db.execute(select(User.id).where(User.role == Role.admin)).first():
                return None
            password = admin_password or secrets.token_urlsafe(12)
            create_user(db, "admin", Role.admin, password)
            return FirstAdmin("admin", password)
    finally:
        engine.dispose()


def describe_database_error(database_url: str, exc: BaseException) -> str:
    """``DEMOAT_DATABASE_URL=postgresql+psycopg://user:***@host/db: connection refused`` and the like."""
    from sqlalchemy.engine import make_url

    try:
        shown = make_url(database_url).render_as_string(hide_password=True)
    except Exception:
        shown = "(not a database URL)"
    reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    first = reason[0] if reason else type(exc).__name__
    return (
        f"cannot use DEMOAT_DATABASE_URL={shown}: {first[:300]} "
        "(fix the URL, or start the database; e.g. postgresql+psycopg://user:password@host:5432/demoat)"
    )
