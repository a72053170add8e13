"""Fixtures of the service tests: a real PostgreSQL database (created for this run), a real Redis,
a real Celery worker, the app in-process and on a real port, people of every role, the browser."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from tests.helpers import (
    BROWSER_FLAGS,
    PG_SERVER,
    REDIS_DB,
    REDIS_SERVER,
    ROOT,
    RUN_ID,
    TEST_DB,
    WEBGL_BROWSER_FLAGS,
    Person,
    create_pg_database,
    drop_pg_database,
    launch_chromium,
    wait_for,
)

DATA_DIR = Path(os.environ["DEMOAT_DATA_DIR"])  # set by tests/conftest.py


@pytest.fixture(scope="session", autouse=True)
def services():
    """The test database, migrated, and an empty Redis database; dropped after the run."""
    try:
        create_pg_database(TEST_DB)
    except Exception as e:  # the suite is about real services: say clearly what is missing
        pytest.exit(f"PostgreSQL at {PG_SERVER} is needed for the service tests: {e}", returncode=3)
    import redis

    try:
        redis.Redis.from_url(f"{REDIS_SERVER}/{REDIS_DB}").flushdb()
    except Exception as e:
        pytest.exit(f"Redis at {REDIS_SERVER} is needed for the service tests: {e}", returncode=3)
    from server.migrate import upgrade

    upgrade(os.environ["DEMOAT_DATABASE_URL"])
    yield
    from server.db import get_engine

    get_engine().dispose()
    drop_pg_database(TEST_DB)


@pytest.fixture
def clean_db():
    """Empty every table before the test (the schema stays), but the workers' heartbeats."""
    import shutil

    from server.db import get_engine
    from server.models import Base
    from server.settings import get_settings

    names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables if t.name != "workers")
    with get_engine().begin() as c:
        c.exec_driver_sql(f"TRUNCATE {names} RESTART IDENTITY CASCADE")
    settings = get_settings()
    for d in (settings.storage_dir, settings.upload_dir, settings.work_dir):
        shutil.rmtree(d, ignore_errors=True)  # ids restart with the tables: so must the blobs
    yield


@pytest.fixture
def db(clean_db):
    from server.db import get_sessionmaker

    s = get_sessionmaker()()
    yield s
    s.close()


@pytest.fixture
def client(clean_db):
    from fastapi.testclient import TestClient

    from server.app import create_app

    with TestClient(create_app()) as c:
        yield c


@pytest.fixture
def people(clean_db) -> dict[str, Person]:
    """One user of each role, with a password and an API token."""
    from server.auth import create_user, issue_token
    from server.db import session_scope
    from server.models import Role, TokenKind

    out = {}
    with session_scope() as s:
        for role in Role:
            pw = f"pw-{role.value}-123"
            u = create_user(s, f"{role.value}1", role, pw)
            _, secret = issue_token(s, u, TokenKind.api, name="test")
            out[role.value] = Person(u.id, u.username, role.value, secret, pw)
    return out


@pytest.fixture(scope="session")
def celery_worker():
    """A real Celery worker process on the cpu and gpu queues, against the test Redis and database."""
    from server.db import session_scope
    from server.models import Worker
    from server.up import worker_argv

    hostname = f"test-{RUN_ID}@localhost"
    log = open(DATA_DIR / "worker.log", "w")
    proc = subprocess.Popen(
        worker_argv(1, "cpu,gpu", hostname),  # the worker `demoat up` runs
        cwd=ROOT,
        env=dict(os.environ),
        stdout=log,
        stderr=subprocess.STDOUT,
    )

    def ready():
        if proc.poll() is not None:
            raise AssertionError(f"worker exited: {(DATA_DIR / 'worker.log').read_text()[-3000:]}")
        with session_scope() as s:
            w = s.get(Worker, hostname)
            return w is not None and w.stopped_at is None

    wait_for(ready, timeout=60, what="the Celery worker's first heartbeat")
    yield proc
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


@pytest.fixture
def live_server(clean_db):
    """The app on a real port (for HTTP clients such as tuspy and the browser)."""
    import socket
    import threading

    import uvicorn

    from server.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, timeout=20, what="the test server")
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(timeout=10)


@pytest.fixture
def processed_demo(db, people, processed_episode):
    """make(**fields): a demo waiting for review whose artifacts are the processed episode's,
    published to the blob store as the pipeline publishes them."""
    import json

    from server.models import Demo, DemoStatus, Task
    from server.settings import get_settings
    from server.storage import get_blob_store
    from workers.pipeline.service import publish_outputs
    from workers.pipeline.stages import OUTPUTS

    store = get_blob_store(get_settings().storage_dir)
    quality = json.loads((processed_episode / "quality.json").read_text())

    def make(owner: str = "demonstrator", flags: list[dict] | None = None, **fields) -> Demo:
        q = {"metrics": quality["metrics"], "flags": quality["flags"] if flags is None else flags}
        demo = Demo(
            owner_id=people[owner].id,
            task=Task.push,
            status=DemoStatus.needs_review,
            quality=q,
            flag_count=len(q["flags"]),
            filename="push.mp4",
            **fields,
        )
        db.add(demo)
        db.commit()
        for stage in OUTPUTS:
            publish_outputs(store, demo.id, processed_episode, stage)
        return demo

    return make


@pytest.fixture(scope="module")
def browser():
    """Chromium for the pages without WebGL."""
    yield from launch_chromium(BROWSER_FLAGS)


@pytest.fixture(scope="module")
def webgl_browser():
    """Chromium with software WebGL, for the pages that embed the 3D view."""
    yield from launch_chromium(WEBGL_BROWSER_FLAGS)
