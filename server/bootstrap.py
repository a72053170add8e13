"""First start: the database schema and an admin who can log in."""

from __future__ import annotations

import secrets
from dataclasses import dataclass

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


def prepare_database(database_url: str, admin_password: str | None = None) -> FirstAdmin | None:
    """Migrate to the newest schema; create ``admin`` if there is no admin yet.

    Returns the new admin's credentials (to print once), or None when one already existed.
    """
    upgrade(database_url)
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
