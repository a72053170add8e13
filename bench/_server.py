"""A bench's own API on loopback (bench/fuzz.py, bench/load.py): a fresh data directory with the
embedded settings (SQLite, the SQL broker) or PostgreSQL + Redis, a child process that prepares the
database, and uvicorn started as ``demoat up`` starts it (``server.up.api_argv``) on a free port.

Example::

    data, env = bench_env("demoat-fuzz-", database_url=None, broker_url=None, DEMOAT_SECRET_KEY="fuzz")
    tokens = run_child(env, "print('prepared')")
    with api_server(env, data) as base:
        httpx.get(f"{base}/api/health")
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

from robot.local_service import free_port
from server.up import api_argv

ROOT = Path(__file__).resolve().parent.parent


def bench_env(prefix: str, database_url: str | None, broker_url: str | None, **settings: str) -> tuple[Path, dict]:
    """A fresh data directory and the environment for the bench's processes: no ``DEMOAT_*`` of the
    caller's, warnings only, ``settings`` on top; PostgreSQL and Redis where their URLs are given."""
    data = Path(tempfile.mkdtemp(prefix=prefix))
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEMOAT_")}
    env.update(DEMOAT_DATA_DIR=str(data), DEMOAT_LOG_LEVEL="WARNING", PYTHONPATH=str(ROOT), **settings)
    if database_url:
        env["DEMOAT_DATABASE_URL"] = database_url
    if broker_url:
        env.update(DEMOAT_BROKER_URL=broker_url, DEMOAT_RESULT_BACKEND=broker_url)
    return data, env


def configuration(database_url: str | None, broker_url: str | None) -> str:
    """The bench's configuration in words, for its table."""
    return ("PostgreSQL" if database_url else "SQLite") + (" + Redis" if broker_url else " + SQL broker")


def run_child(env: dict, code: str, timeout_s: float = 300) -> str:
    """Run ``code`` in a Python child with ``env`` (settings are per process); its stdout. The code
    starts after the database is migrated and has an admin (``prepare_database``)."""
    setup = (
        "from server.bootstrap import prepare_database\n"
        "from server.settings import get_settings\n"
        "prepare_database(get_settings().database_url, 'bench-admin-password')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", setup + code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s
    )
    if out.returncode != 0:
        raise SystemExit(f"could not prepare the database: {out.stderr[-2000:]}")
    return out.stdout


@contextlib.contextmanager
def api_server(env: dict, data: Path, ready_s: float = 30.0) -> Iterator[str]:
    """The API in its own process on 127.0.0.1 (its log in ``data/api.log``); yields its base URL
    once it answers, and stops it afterwards."""
    port = free_port()
    with open(data / "api.log", "w") as log:
        api = subprocess.Popen(
            [*api_argv("127.0.0.1", port), "--log-level", "warning"],
            env=env,
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + ready_s
            while True:
                try:
                    httpx.get(f"{base}/api/auth/me", timeout=1)
                    break
                except httpx.TransportError:
                    if api.poll() is not None or time.monotonic() > deadline:
                        raise SystemExit(f"the API did not start: see {data / 'api.log'}") from None
                    time.sleep(0.1)
            yield base
        finally:
            api.terminate()
            api.wait(timeout=30)
