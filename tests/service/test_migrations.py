"""Migrations upgrade, downgrade and upgrade again on SQLite and PostgreSQL, and match the models."""

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from server.db import make_engine
from server.migrate import downgrade, upgrade
from server.models import Base
from tests.helpers import RUN_ID, create_pg_database, drop_pg_database

EXPECTED = {t.name for t in Base.metadata.sorted_tables}


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'm.sqlite'}"
    else:
        name = f"demoat_mig_{RUN_ID}"
        url = create_pg_database(name)
        yield url
        drop_pg_database(name)


def tables(url: str) -> set[str]:
    eng = make_engine(url, pooled=False)
    try:
        return set(inspect(eng).get_table_names()) - {"alembic_version"}
    finally:
        eng.dispose()


def test_round_trip(database_url):
    upgrade(database_url)
    assert tables(database_url) == EXPECTED
    downgrade(database_url, "base")
    assert tables(database_url) == set()
    upgrade(database_url)
    assert tables(database_url) == EXPECTED


def test_models_and_migrations_agree(database_url):
    upgrade(database_url)
    eng = make_engine(database_url, pooled=False)
    with eng.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    eng.dispose()
    assert diff == [], f"models changed without a migration: {diff}"


def test_every_job_kind_can_be_stored_and_downgrade_removes_the_new_ones(database_url):
    """Enums are CHECK constraints: a kind added to the model needs its migration too."""
    from sqlalchemy.orm import Session

    from server.models import Job, JobKind

    upgrade(database_url)
    eng = make_engine(database_url, pooled=False)
    with Session(eng) as s:
        s.add_all([Job(kind=k, params={}, queue="cpu") for k in JobKind])
        s.commit()
        assert {j.kind for j in s.query(Job)} == set(JobKind)
    eng.dispose()
    downgrade(database_url, "0004")  # the kinds 0005 added go, with their jobs
    upgrade(database_url)
    eng = make_engine(database_url, pooled=False)
    with Session(eng) as s:
        assert JobKind.build_dataset not in {j.kind for j in s.query(Job)}
    eng.dispose()
