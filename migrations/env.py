"""Alembic environment: the URL comes from DemoAT's settings unless the caller set one."""

from __future__ import annotations

from alembic import context

from server.db import make_engine
from server.models import Base
from server.settings import get_settings

config = context.config
url = config.get_main_option("sqlalchemy.url") or get_settings().database_url


def run_offline() -> None:
    context.configure(url=url, target_metadata=Base.metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    engine = make_engine(url, pooled=False)
    with engine.connect() as connection:
        # Batch mode lets ALTER-style migrations (and their downgrades) run on SQLite.
        context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
