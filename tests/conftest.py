"""Test fixtures: a real PostgreSQL database, a real Redis and a real Celery worker.

The environment is set before any DemoAT module is imported, because settings, the database
engine and the Celery app are read once per process. Set DEMOAT_TEST_PG (a server URL without a
database) or DEMOAT_TEST_REDIS to point elsewhere.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PG_SERVER = os.environ.get("DEMOAT_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432")
REDIS_SERVER = os.environ.get("DEMOAT_TEST_REDIS", "redis://127.0.0.1:6379")
RUN_ID = f"{os.getpid()}_{secrets.token_hex(3)}"
TEST_DB = f"demoat_test_{RUN_ID}"
REDIS_DB = 9
DATA_DIR = Path(tempfile.mkdtemp(prefix="demoat-test-"))
ARTIFACTS = ROOT / "test-artifacts"

os.environ.update(
    DEMOAT_DATA_DIR=str(DATA_DIR),
    DEMOAT_DATABASE_URL=f"{PG_SERVER}/{TEST_DB}",
    DEMOAT_BROKER_URL=f"{REDIS_SERVER}/{REDIS_DB}",
    DEMOAT_RESULT_BACKEND=f"{REDIS_SERVER}/{REDIS_DB}",
    DEMOAT_SECRET_KEY="test-secret",
    DEMOAT_WORKER_HEARTBEAT_SECONDS="1",
    DEMOAT_WORKER_STALE_SECONDS="10",
    DEMOAT_LOG_JSON="true",
)


def _admin_engine():
    from sqlalchemy import create_engine

    return create_engine(f"{PG_SERVER}/postgres", isolation_level="AUTOCOMMIT")


def create_pg_database(name: str) -> str:
    with _admin_engine().connect() as c:
        c.exec_driver_sql(f'CREATE DATABASE "{name}"')
    return f"{PG_SERVER}/{name}"


def drop_pg_database(name: str) -> None:
    eng = _admin_engine()
    with eng.connect() as c:
        c.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    eng.dispose()


def pytest_configure(config) -> None:
    try:
        create_pg_database(TEST_DB)
    except Exception as e:  # the suite is about real services: say clearly what is missing
        raise pytest.UsageError(f"PostgreSQL at {PG_SERVER} is needed for the tests: {e}") from e
    import redis

    try:
        redis.Redis.from_url(f"{REDIS_SERVER}/{REDIS_DB}").flushdb()
    except Exception as e:
        raise pytest.UsageError(f"Redis at {REDIS_SERVER} is needed for the tests: {e}") from e
    from server.migrate import upgrade

    upgrade(os.environ["DEMOAT_DATABASE_URL"])


def pytest_unconfigure(config) -> None:
    from server.db import get_engine

    get_engine().dispose()
    drop_pg_database(TEST_DB)


@pytest.fixture
def clean_db():
    """Empty every table before the test (the schema stays), but the workers' heartbeats."""
    from server.db import get_engine
    from server.models import Base

    names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables if t.name != "workers")
    with get_engine().begin() as c:
        c.exec_driver_sql(f"TRUNCATE {names} RESTART IDENTITY CASCADE")
    import shutil

    from server.settings import get_settings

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


class Person:
    def __init__(self, user_id: int, username: str, role: str, token: str, password: str) -> None:
        self.id, self.username, self.role, self.token, self.password = user_id, username, role, token, password

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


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


def wait_for(predicate, timeout: float = 30.0, interval: float = 0.2, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


@pytest.fixture(scope="session")
def celery_worker():
    """A real Celery worker process on the cpu and gpu queues, against the test Redis and database."""
    from server.db import session_scope
    from server.models import Worker

    hostname = f"test-{RUN_ID}@localhost"
    log = open(DATA_DIR / "worker.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "celery", "-A", "workers.celery_app", "worker", "--queues", "cpu,gpu",
         "--concurrency", "1", "--hostname", hostname, "--loglevel", "INFO", "--without-gossip",
         "--without-mingle"],
        cwd=ROOT, env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT,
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


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def sim_videos(tmp_path_factory):
    """Small simulated demonstrations, recorded once per test session."""
    from sim.record import EpisodeConfig, record_episode

    root = tmp_path_factory.mktemp("sim-videos")
    out = {}
    for name, cfg in {
        "push": EpisodeConfig(task="push", seed=31, width=320, height=240),
        "stack": EpisodeConfig(task="stack", seed=32, width=320, height=240),
    }.items():
        record_episode(cfg, root / name)
        out[name] = root / name
    return out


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


@pytest.fixture(scope="session")
def processed_episode(sim_videos, tmp_path_factory):
    """The pipeline's workspace for one simulated push episode, run once per session."""
    from workers.pipeline.offline import run_offline

    ws = tmp_path_factory.mktemp("processed") / "push"
    run_offline(sim_videos["push"] / "video.mp4", ws, mask=sim_videos["push"] / "tool_mask.png")
    return ws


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
        demo = Demo(owner_id=people[owner].id, task=Task.push, status=DemoStatus.needs_review, quality=q,
                    flag_count=len(q["flags"]), filename="push.mp4", **fields)
        db.add(demo)
        db.commit()
        for stage in OUTPUTS:
            publish_outputs(store, demo.id, processed_episode, stage)
        return demo

    return make
