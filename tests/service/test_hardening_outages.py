"""Issue 11, outages: nothing a client or a broken broker does freezes the API for everyone.

Each test runs the real thing (an API on a port, PostgreSQL or the embedded SQLite, Redis or the
SQL broker, real workers) and bounds every wait: a frozen event loop shows up as a timeout here,
never as a hung suite.
"""

from __future__ import annotations

import base64
import concurrent.futures
import os
import secrets
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import httpx
import pytest

from robot.local_service import free_port
from server.up import worker_argv
from tests.helpers import REDIS_DB, REDIS_SERVER, ROOT, RUN_ID, wait_for

TUS = {"Tus-Resumable": "1.0.0"}
OCTETS = {**TUS, "Content-Type": "application/offset+octet-stream"}


def b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


class Api:
    """The API as its own process (uvicorn, as `demoat api` runs it) with the given settings."""

    def __init__(self, tmp: Path, env: dict[str, str]) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = tmp / f"api-{self.port}.log"
        self.log = open(self.log_path, "w")
        full = {**os.environ, "DEMOAT_SWEEP_INTERVAL_S": "1", **env}
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uvicorn",
                "server.app:create_app",
                "--factory",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--no-access-log",
            ],
            cwd=ROOT,
            env=full,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

        def up():
            assert self.proc.poll() is None, self.log_path.read_text()[-3000:]
            try:
                return httpx.get(f"{self.url}/api/auth/me", timeout=2).status_code == 401
            except httpx.TransportError:
                return False

        wait_for(up, timeout=60, interval=0.2, what="the API process")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.log.close()


def sqlite_env(tmp: Path) -> tuple[dict[str, str], str]:
    """Embedded settings (SQLite, the SQL broker) in a fresh data directory, migrated."""
    from server.migrate import upgrade

    data = tmp / "data"
    data.mkdir()
    url = f"sqlite:///{data / 'demoat.sqlite'}"
    upgrade(url)
    env = {
        "DEMOAT_DATA_DIR": str(data),
        "DEMOAT_DATABASE_URL": url,
        "DEMOAT_BROKER_URL": f"sqla+sqlite:///{data / 'broker.sqlite'}",
        "DEMOAT_RESULT_BACKEND": f"db+sqlite:///{data / 'results.sqlite'}",
        "DEMOAT_STORAGE_DIR": "",
    }
    env = {k: v for k, v in env.items() if v}
    return env, url


def token_for(url: str, username: str = "demo1", role: str = "demonstrator") -> str:
    from sqlalchemy.orm import Session

    from server.auth import create_user, issue_token
    from server.db import make_engine
    from server.models import Role, TokenKind

    engine = make_engine(url, pooled=False)
    try:
        with Session(engine) as s, s.begin():
            u = create_user(s, username, Role(role), "pw-long-enough-1")
            _, secret = issue_token(s, u, TokenKind.api)
        return secret
    finally:
        engine.dispose()


def part_file(data_dir: Path, upload_url: str) -> Path:
    return data_dir / "uploads" / f"{upload_url.rsplit('/', 1)[1]}.part"


def two_patches(base: str, token: str, data_dir: Path) -> None:
    """A PATCH streams slowly; a retry of it (offset 0) must get 409 at once, health must keep
    answering meanwhile, and the file must hold exactly the first PATCH's bytes."""
    h = {"Authorization": f"Bearer {token}"}
    length = 300_000
    r = httpx.post(
        f"{base}/api/uploads",
        headers={**h, **TUS, "Upload-Length": str(length), "Upload-Metadata": f"task {b64('push')}"},
        timeout=10,
    )
    assert r.status_code == 201, r.text
    url = base + r.headers["Location"]
    first = secrets.token_bytes(200_000)
    u = urlparse(url)
    with socket.create_connection((u.hostname, u.port), timeout=20) as s:
        s.sendall(
            (
                f"PATCH {u.path} HTTP/1.1\r\nHost: {u.netloc}\r\nTus-Resumable: 1.0.0\r\n"
                f"Authorization: Bearer {token}\r\nContent-Type: application/offset+octet-stream\r\n"
                f"Upload-Offset: 0\r\nContent-Length: {len(first)}\r\n\r\n"
            ).encode()
            + first[:50_000]
        )
        time.sleep(0.5)  # the first PATCH holds the upload and waits for the rest of its body
        started = time.monotonic()
        retry = httpx.patch(
            url, headers={**h, **OCTETS, "Upload-Offset": "0"}, content=secrets.token_bytes(1000), timeout=10
        )
        assert retry.status_code == 409, retry.text
        assert time.monotonic() - started < 3
        health = httpx.get(f"{base}/api/health", timeout=5)  # the event loop is free
        assert health.status_code in (200, 503) and "database" in health.json()
        s.sendall(first[50_000:])
        reply = s.recv(4096).decode(errors="replace")
        assert reply.startswith("HTTP/1.1 204"), reply
    head = httpx.head(url, headers={**h, **TUS}, timeout=5)
    assert head.headers["Upload-Offset"] == str(len(first))
    assert part_file(data_dir, url).read_bytes() == first  # exactly one body, not two interleaved
    # after the first PATCH ended, the upload is free again: the client resumes from its offset
    rest = secrets.token_bytes(1000)
    r = httpx.patch(url, headers={**h, **OCTETS, "Upload-Offset": str(len(first))}, content=rest, timeout=10)
    assert r.status_code == 204 and part_file(data_dir, url).read_bytes() == first + rest


def test_two_patches_to_one_upload_postgresql(live_server, people):
    from server.settings import get_settings

    two_patches(live_server, people["demonstrator"].token, get_settings().data_dir)


def test_two_patches_to_one_upload_sqlite(tmp_path):
    env, url = sqlite_env(tmp_path)
    token = token_for(url)
    api = Api(tmp_path, env)
    try:
        two_patches(api.url, token, Path(env["DEMOAT_DATA_DIR"]))
    finally:
        api.stop()


def health_in_a_loop(base: str, threads: int = 2, calls: int = 15) -> None:
    def run(_):
        out = []
        for _ in range(calls):
            t = time.monotonic()
            r = httpx.get(f"{base}/api/health", timeout=10)
            out.append((r.json()["broker"]["ok"], time.monotonic() - t))
        return out

    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        results = [x for chunk in pool.map(run, range(threads)) for x in chunk]
    assert all(ok for ok, _ in results), results
    assert max(t for _, t in results) < 5, results


def test_health_in_a_loop_embedded_sql_broker(tmp_path):
    env, _ = sqlite_env(tmp_path)
    api = Api(tmp_path, env)
    try:
        health_in_a_loop(api.url, threads=2, calls=20)
    finally:
        api.stop()


def test_health_in_a_loop_redis(live_server):
    health_in_a_loop(live_server, threads=4, calls=10)


class HungBroker:
    """A port that completes TCP handshakes (the kernel's backlog) but never answers: Redis
    stopped with SIGSTOP looks like this."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(64)
        self.port = self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()


def upload_video(base: str, token: str, video: Path, timeout: float) -> tuple[httpx.Response, float]:
    data = video.read_bytes()
    started = time.monotonic()
    r = httpx.post(
        f"{base}/api/uploads",
        headers={
            "Authorization": f"Bearer {token}",
            **OCTETS,
            "Upload-Length": str(len(data)),
            "Upload-Metadata": f"task {b64('push')},filename {b64('v.mp4')}",
        },
        content=data,
        timeout=timeout,
    )
    return r, time.monotonic() - started


def others_keep_answering(base: str, token: str, during) -> list[float]:
    """Latencies of other users' requests (demo list, login page) while ``during()`` runs."""
    latencies: list[float] = []
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        fut = pool.submit(during)
        while not fut.done():
            t = time.monotonic()
            r = httpx.get(f"{base}/api/demos", headers={"Authorization": f"Bearer {token}"}, timeout=10)
            assert r.status_code == 200
            latencies.append(time.monotonic() - t)
            time.sleep(0.05)
        fut.result()
    return latencies


@pytest.mark.parametrize("broker", ["refused", "hung"])
def test_a_broker_that_is_down_or_hung_freezes_nothing_and_loses_nothing(broker, tmp_path, people, sim_videos):
    """Uploads answer within 8 s, other requests within 1 s; the demo stays queued and is sent
    when the broker is back (a Redis started on the port that was refusing)."""
    import redis

    from server.db import get_sessionmaker
    from server.models import Demo

    hung = HungBroker() if broker == "hung" else None
    port = hung.port if hung else free_port()
    env = {"DEMOAT_BROKER_URL": f"redis://127.0.0.1:{port}/0", "DEMOAT_RESULT_BACKEND": f"redis://127.0.0.1:{port}/0"}
    api = Api(tmp_path, env)
    other = people["annotator"].token
    try:
        t = time.monotonic()
        health = httpx.get(f"{api.url}/api/health", timeout=10)
        assert health.status_code == 503 and not health.json()["broker"]["ok"]
        assert time.monotonic() - t < 5
        result = {}

        def upload():
            result["r"], result["s"] = upload_video(
                api.url, people["demonstrator"].token, sim_videos["push"] / "video.mp4", timeout=30
            )

        latencies = others_keep_answering(api.url, other, upload)
        r, took = result["r"], result["s"]
        assert r.status_code == 201, r.text
        assert took < 8, f"the upload took {took:.1f} s with the broker {broker}"
        assert max(latencies) < 1.0, latencies
        demo_id = int(r.headers["X-Demo-Id"])
        with get_sessionmaker()() as db:
            demo = db.get(Demo, demo_id)
            assert demo.status.value == "processing" and demo.pipeline_queued_at is not None
            assert demo.failure_reason is None
        if hung:
            return
        # the broker comes back: the sweeper sends the queued chain, nothing was lost
        server = subprocess.Popen(
            ["redis-server", "--port", str(port), "--save", "", "--appendonly", "no"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:

            def sent():
                with get_sessionmaker()() as db:
                    return db.get(Demo, demo_id).pipeline_queued_at is None

            wait_for(sent, timeout=30, what="the sweeper to send the queued chain")
            assert redis.Redis(port=port).llen("cpu") == 1  # the first stage's message, waiting for a worker
        finally:
            server.terminate()
            server.wait(timeout=10)
    finally:
        api.stop()
        if hung:
            hung.close()


def test_storage_health_has_no_false_failures_under_concurrency(tmp_path):
    from server.storage import LocalBlobStore

    store = LocalBlobStore(tmp_path / "blobs")
    errors = []

    def check(_):
        try:
            store.check()
        except Exception as e:  # noqa: BLE001 - collected and asserted below
            errors.append(e)

    with concurrent.futures.ThreadPoolExecutor(32) as pool:
        list(pool.map(check, range(2000)))
    assert errors == []
    assert list(store.list("")) == []  # no probe left behind


def test_a_claimed_stale_stage_is_queued_in_the_claims_transaction(db, people):
    """The sweeper's claim and the demo's queued mark commit together: were the process to stop
    between the claim and the send, the next sweep (any API process) still sends the chain."""
    from datetime import timedelta

    from server.models import Demo, DemoStage, DemoStatus, StageStatus, Task, utcnow
    from server.queue import _send_queued, claim_stale_stages

    def demo_with(beat_s_ago: float, status: DemoStatus = DemoStatus.processing) -> Demo:
        demo = Demo(owner_id=people["demonstrator"].id, task=Task.push, status=status)
        db.add(demo)
        db.flush()
        for pos, name in enumerate(("probe", "reconstruct")):
            running = name == "probe"
            beat = utcnow() - timedelta(seconds=beat_s_ago) if running else None
            status = StageStatus.running if running else StageStatus.pending
            db.add(DemoStage(demo_id=demo.id, name=name, position=pos, status=status, beat_at=beat))
        db.commit()
        return demo

    dead, alive, rejected = demo_with(60), demo_with(1), demo_with(60, DemoStatus.rejected)
    # a hand-off that never happened: probe done, its worker gone before Celery sent the next
    dropped = demo_with(60)
    first, second = sorted(dropped.stages, key=lambda s: s.position)
    first.status, second.beat_at, first.beat_at = StageStatus.done, first.beat_at, None
    db.commit()
    assert claim_stale_stages(db, 30) == sorted([dead.id, dropped.id])
    assert claim_stale_stages(db, 30) == []  # claimed once, by one sweeper
    db.expire_all()
    probe = {d.id: next(s for s in d.stages if s.name == "probe") for d in (dead, alive, rejected)}
    assert probe[dead.id].status == StageStatus.pending and "sent again" in probe[dead.id].error
    assert dead.pipeline_queued_at is not None and dead.status == DemoStatus.processing
    assert probe[alive.id].status == StageStatus.running and alive.pipeline_queued_at is None
    assert rejected.pipeline_queued_at is None  # a reviewer's verdict is not undone by a sweep
    handed = next(s for s in dropped.stages if s.name == "reconstruct")
    assert handed.status == StageStatus.pending and handed.beat_at is None and "before sending it" in handed.error
    assert dropped.pipeline_queued_at is not None
    # queued this instant: a sweep leaves it to the process that claimed it for a publish's time
    assert _send_queued(db) == 0
    db.expire_all()
    assert dead.pipeline_queued_at is not None


def test_a_worker_that_dies_between_two_stages_leaves_a_beat_the_sweeper_answers(db, people, sim_videos, tmp_path):
    """Celery sends a chain's next stage after the task returns; a worker killed in between used to
    leave the demo processing for ever. The finished stage leaves a hand-off beat on the next one,
    which the stage task clears once the next is sent, and which the sweeper answers if it goes stale."""
    from server.models import Demo, StageStatus, Task, User
    from server.queue import claim_stale_stages
    from server.settings import get_settings
    from server.uploads import DemoFields, complete
    from workers.pipeline.service import run_stage
    from workers.tasks import stage as stage_task

    data = tmp_path / "v.mp4"
    data.write_bytes((sim_videos["push"] / "video.mp4").read_bytes())
    owner = db.get(User, people["demonstrator"].id)
    demo, _ = complete(db, get_settings(), owner, data, DemoFields(task=Task.push, filename="video.mp4"))
    demo_id = demo.id

    def pending() -> list:
        db.expire_all()
        return sorted(
            (s for s in db.get(Demo, demo_id).stages if s.status == StageStatus.pending), key=lambda s: s.position
        )

    assert pending()[0].beat_at is None
    assert run_stage(demo_id, "probe") == "done"  # ... and the worker dies before Celery sends the next
    nxt = pending()[0]
    assert nxt.beat_at is not None and all(s.beat_at is None for s in pending()[1:])
    assert claim_stale_stages(db, 30) == []  # not stale yet: the worker may be sending it now
    assert claim_stale_stages(db, 0) == [demo_id]
    nxt = next(s for s in pending() if s.name == nxt.name)
    assert nxt.beat_at is None and "before sending it" in nxt.error
    assert db.get(Demo, demo_id).pipeline_queued_at is not None  # the next sweep sends the chain
    # the other ending: the next stage ran, Celery sent the one after it, the task's hook clears the beat
    assert run_stage(demo_id, nxt.name) in ("done", "skipped")
    assert pending()[0].beat_at is not None
    later = pending()[1]  # a hand-off of a later stage's own, which this one must leave alone
    later.beat_at = pending()[0].beat_at
    db.commit()
    stage_task.on_success("done", "task-id", (demo_id, nxt.name), {})
    assert pending()[0].beat_at is None and pending()[1].beat_at is not None
    pending()[1].beat_at = None
    db.commit()
    assert claim_stale_stages(db, 0) == []


def test_a_copy_of_a_stage_beating_elsewhere_stands_down_and_a_silent_one_is_taken_over(db, people, monkeypatch):
    """A second chain's copy of a stage (the sweeper resent it) must not run it beside the live
    worker: it watches the beat for three periods. A beat that does not move is taken over."""
    from server.models import Demo, DemoStage, DemoStatus, StageStatus, Task, utcnow
    from server.settings import get_settings
    from workers.heartbeat import StageBeat
    from workers.pipeline.service import beating_elsewhere

    monkeypatch.setattr(get_settings(), "worker_heartbeat_seconds", 0.2)
    demo = Demo(owner_id=people["demonstrator"].id, task=Task.push, status=DemoStatus.processing)
    db.add(demo)
    db.flush()
    db.add(DemoStage(demo_id=demo.id, name="probe", position=0, status=StageStatus.running, beat_at=utcnow()))
    db.add(DemoStage(demo_id=demo.id, name="frames", position=1))
    db.commit()
    with StageBeat(demo.id, "probe", every=0.2):  # the live worker's beat
        assert beating_elsewhere(demo.id, "probe")
    assert not beating_elsewhere(demo.id, "probe")  # its beats stopped: this copy takes it over
    assert not beating_elsewhere(demo.id, "frames")  # pending: nothing runs it
    with StageBeat(demo.id, "frames", every=0.2):
        db.expire_all()
        assert db.get(Demo, demo.id).stages[1].beat_at is None  # a pending stage is not beaten


# --- a worker that dies mid-stage --------------------------------------------------------------

MID = "reconstruct"  # the stage a worker is killed in
RECOVERY = {"DEMOAT_SWEEP_INTERVAL_S": "1", "DEMOAT_STAGE_STALE_SECONDS": "6", "DEMOAT_WORKER_HEARTBEAT_SECONDS": "1"}


def stages(base: str, headers: dict, demo_id: int) -> dict:
    r = httpx.get(f"{base}/api/demos/{demo_id}", headers=headers, timeout=10)
    return r.json()


def kill_mid_stage(base: str, headers: dict, demo_id: int, worker_pid) -> str:
    """Wait for the reconstruction to run, then SIGKILL the whole worker (its process group).

    The longest stage: the kill lands mid-work, not in the hand-off between two stages (a test of
    its own above)."""

    def running():
        d = stages(base, headers, demo_id)
        return next((s["name"] for s in d["stages"] if s["status"] == "running" and s["name"] == MID), None)

    name = wait_for(running, timeout=120, interval=0.1, what=f"the {MID} stage to start")
    os.killpg(worker_pid(), signal.SIGKILL)
    return name


def wait_recovered(base: str, headers: dict, demo_id: int, killed: str) -> dict:
    def finished():
        d = stages(base, headers, demo_id)
        return d if d["status"] not in ("processing", "uploaded") else None

    d = wait_for(finished, timeout=240, interval=0.5, what=f"the demo to finish after its {killed} stage was killed")
    stage = next(s for s in d["stages"] if s["name"] == killed)
    assert stage["status"] in ("done", "skipped"), d
    assert stage["attempts"] >= 2, d
    return d


@pytest.mark.slow
def test_worker_killed_mid_stage_embedded_up_restarts_it_and_recovers(tmp_path, sim_videos):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEMOAT_")}
    env.update(RECOVERY, PYTHONPATH=str(ROOT))  # the checkout, whatever the venv has installed
    port = free_port()
    log_path = tmp_path / "up.log"
    log = open(log_path, "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "server.cli",
            "up",
            "--port",
            str(port),
            "--data-dir",
            str(tmp_path / "data"),
            "--admin-password",
            "a-long-admin-password",
        ],
        cwd=tmp_path,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:

        def healthy():
            assert proc.poll() is None, log_path.read_text()[-3000:]
            try:
                return httpx.get(f"{base}/api/health", timeout=5).status_code == 200
            except httpx.TransportError:
                return False

        wait_for(healthy, timeout=120, interval=0.5, what="demoat up to be healthy")
        c = httpx.Client(base_url=base, timeout=30)
        login = {"username": "admin", "password": "a-long-admin-password"}
        assert c.post("/api/auth/login", json=login).status_code == 200
        headers = {"X-DemoAT-CSRF": "1"}
        video = sim_videos["push"] / "video.mp4"
        r = c.post(
            "/api/demos",
            headers=headers,
            data={"task": "push"},
            files={"file": ("v.mp4", video.read_bytes(), "video/mp4")},
        )
        assert r.status_code == 201, r.text
        demo_id = r.json()["id"]

        def worker_pid() -> int | None:
            out = subprocess.run(["pgrep", "-P", str(proc.pid), "-f", "celery"], capture_output=True, text=True)
            return int(out.stdout.split()[0]) if out.stdout.split() else None

        old = wait_for(worker_pid, timeout=10, what=f"the worker process: {log_path.read_text()[-3000:]}")

        def running():  # through the admin's session cookie (the longest stage: see kill_mid_stage)
            d = c.get(f"/api/demos/{demo_id}").json()
            return next((s["name"] for s in d["stages"] if s["status"] == "running" and s["name"] == MID), None)

        killed = wait_for(running, timeout=120, interval=0.1, what=f"the {MID} stage to start")
        os.killpg(old, signal.SIGKILL)
        wait_for(lambda: "starting it again" in log_path.read_text(), timeout=10, what="the supervisor to notice")
        wait_for(lambda: worker_pid() not in (None, old), timeout=30, what="a new worker")
        assert proc.poll() is None  # the API stayed up

        def finished():
            d = c.get(f"/api/demos/{demo_id}").json()
            return d if d["status"] not in ("processing", "uploaded") else None

        try:
            d = wait_for(finished, timeout=240, interval=0.5, what=f"the demo to finish after {killed} was killed")
        except AssertionError as e:  # say what the supervisor, the sweeper and the worker saw
            stuck = c.get(f"/api/demos/{demo_id}").json()
            raise AssertionError(f"{e}\nstages: {stuck['stages']}\nup.log:\n{log_path.read_text()[-6000:]}") from e
        stage = next(s for s in d["stages"] if s["name"] == killed)
        assert stage["status"] in ("done", "skipped") and stage["attempts"] >= 2, d
        wait_for(healthy, timeout=30, what="health to be ok again")
        # item 10: the database, the broker, the secret, the video and the derived files: owner only
        data = tmp_path / "data"
        assert any(data.rglob("video*")) and (data / "demoat.sqlite").exists()
        loose = [
            (str(p), oct(stat.S_IMODE(p.lstat().st_mode)))
            for p in [data, *data.rglob("*")]
            if not p.is_symlink() and stat.S_IMODE(p.lstat().st_mode) & 0o077
        ]
        assert loose == []
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        log.close()


@pytest.mark.slow
def test_worker_killed_mid_stage_redis_is_recovered_without_an_admin(tmp_path, people, sim_videos):
    """With Redis, the killed stage is sent again within seconds, not after the visibility timeout."""
    prefix = f"hardening-{RUN_ID}:"  # our own queues: the suite's shared worker must not take the task
    env = {
        **RECOVERY,
        "DEMOAT_BROKER_KEY_PREFIX": prefix,
        "DEMOAT_BROKER_URL": f"{REDIS_SERVER}/{REDIS_DB}",
        "DEMOAT_RESULT_BACKEND": f"{REDIS_SERVER}/{REDIS_DB}",
    }
    api = Api(tmp_path, env)
    workers: list[subprocess.Popen] = []
    wlog = open(tmp_path / "worker.log", "w")

    def start_worker() -> subprocess.Popen:
        p = subprocess.Popen(
            worker_argv(1, "cpu", f"hardening-{RUN_ID}-{len(workers)}@localhost"),
            cwd=ROOT,
            env={**os.environ, **env},
            stdout=wlog,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        workers.append(p)
        return p

    try:
        first = start_worker()
        headers = people["admin"].headers
        r = httpx.post(
            f"{api.url}/api/demos",
            headers=headers,
            data={"task": "push"},
            files={"file": ("v.mp4", (sim_videos["push"] / "video.mp4").read_bytes(), "video/mp4")},
            timeout=30,
        )
        assert r.status_code == 201, r.text
        demo_id = r.json()["id"]
        killed = kill_mid_stage(api.url, headers, demo_id, lambda: first.pid)
        first.wait(timeout=10)
        start_worker()  # a replacement (a supervisor or compose restarts it); the message stays unacked
        wait_recovered(api.url, headers, demo_id, killed)
    finally:
        for p in workers:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
        wlog.close()
        api.stop()
