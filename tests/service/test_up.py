"""`demoat up` with embedded defaults: SQLite, the SQL broker, a local blob directory."""

import os
import signal
import subprocess
import sys
import time

import httpx
import pytest

from robot.local_service import free_port
from tests.helpers import ROOT, wait_for

EMBEDDED_ENV = {k: v for k, v in os.environ.items() if not k.startswith("DEMOAT_")}


def test_up_help_lists_the_options():
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "up", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert out.returncode == 0
    for option in ("--host", "--port", "--data-dir", "--workers"):
        assert option in out.stdout


@pytest.mark.slow
def test_up_serves_runs_a_job_and_stops_cleanly(tmp_path):
    port = free_port()
    data = tmp_path / "data"
    log = open(tmp_path / "up.log", "w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "up", "--port", str(port), "--data-dir", str(data)],
        cwd=tmp_path,
        env=dict(EMBEDDED_ENV, DEMOAT_WORKER_HEARTBEAT_SECONDS="1"),
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:

        def healthy():
            assert proc.poll() is None, (tmp_path / "up.log").read_text()[-3000:]
            try:
                r = httpx.get(f"{base}/api/health", timeout=5)
            except httpx.TransportError:
                return None
            return r.json() if r.status_code == 200 else None

        body = wait_for(healthy, timeout=90, interval=0.5, what="demoat up to be healthy")
        assert body["database"]["detail"] == "sqlite" and body["broker"]["detail"] == "sql"
        assert (data / "demoat.sqlite").exists() and (data / "blobs").is_dir()

        printed = (tmp_path / "up.log").read_text()
        assert f"{base}/" in printed
        password = printed.split("with password '")[1].split("'")[0]
        with httpx.Client(base_url=base, timeout=10) as c:
            r = c.post("/api/auth/login", json={"username": "admin", "password": password})
            assert r.status_code == 200 and r.json()["role"] == "admin"
            csrf = {"X-DemoAT-CSRF": "1"}
            r = c.post("/api/jobs", json={"kind": "selftest", "params": {"n": 777}}, headers=csrf)
            assert r.status_code == 201, r.text
            job_id = r.json()["id"]
            job = wait_for(
                lambda: (j := c.get(f"/api/jobs/{job_id}").json())["status"] == "succeeded" and j,
                timeout=60,
                what="the self-test job over the embedded broker",
            )
            assert job["result"]["sum_of_squares"] == sum(k * k for k in range(777))
            assert c.get("/").status_code == 200 and "DemoAT" in c.get("/").text
    finally:
        started = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        elapsed = time.monotonic() - started
    assert code == 0, (tmp_path / "up.log").read_text()[-3000:]
    assert elapsed < 30
    assert "DemoAT stopped." in (tmp_path / "up.log").read_text()
    # every child went with it
    leftover = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True)
    assert leftover.stdout.strip() == ""


@pytest.mark.slow
def test_second_start_keeps_the_first_admin(tmp_path):
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    from server.auth import verify_password
    from server.bootstrap import prepare_database
    from server.db import make_engine
    from server.models import User

    url = f"sqlite:///{tmp_path / 'd.sqlite'}"
    first = prepare_database(url, "first-password")
    again = prepare_database(url)
    assert first is not None and first.username == "admin"
    assert again is None
    engine = make_engine(url, pooled=False)
    with Session(engine) as s:
        users = s.execute(select(User)).scalars().all()
        assert [u.username for u in users] == ["admin"]
        assert verify_password("first-password", users[0].password_hash)
    engine.dispose()


def test_api_alone_serves_for_a_multi_machine_deployment(tmp_path):
    """`demoat api` (docker-compose's api service) starts and answers health."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "api", "--host", "127.0.0.1", "--port", str(port)],
        cwd=tmp_path,
        env=dict(EMBEDDED_ENV, DEMOAT_DATA_DIR=str(tmp_path / "d")),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:

        def answers():
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            try:
                return httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5)
            except httpx.TransportError:
                return None

        r = wait_for(answers, timeout=60, interval=0.3, what="demoat api")
        assert r.status_code in (200, 503) and "database" in r.json()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
