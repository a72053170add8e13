"""A bounded load bench on loopback: demo list, health, login and uploads with 32 concurrent clients,
then the latency other users see during a login flood and during a large upload.

Starts its own API (uvicorn, one process, as ``demoat up`` runs it) on a free 127.0.0.1 port, with the
embedded settings (SQLite, the SQL broker) in a fresh data directory, or PostgreSQL + Redis with
``--database-url`` / ``--broker-url``. No worker runs: uploads end queued on the broker. Every phase
is bounded in time (``--seconds``) and the clients only talk to that port.

    .venv/bin/python -m bench.load --seconds 10
    .venv/bin/python -m bench.load --seconds 10 --database-url postgresql+psycopg://postgres@127.0.0.1/demoat_load \\
        --broker-url redis://127.0.0.1:6379/14

Prints Markdown tables (docs/benchmarks.md has the figures).
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import os
import secrets
import sys
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import httpx
import numpy as np

from bench._server import api_server, bench_env, configuration, run_child

PASSWORD = "load-password-123"


@dataclass
class Phase:
    name: str
    latencies: list[float] = field(default_factory=list)
    errors: int = 0
    statuses: dict[int, int] = field(default_factory=dict)
    seconds: float = 0.0

    def add(self, status: int, latency: float, ok: bool) -> None:
        self.latencies.append(latency)
        self.statuses[status] = self.statuses.get(status, 0) + 1
        if not ok:
            self.errors += 1

    def row(self) -> str:
        lat = np.array(self.latencies or [float("nan")]) * 1000
        n = len(self.latencies)
        p50, p95, p99 = (np.percentile(lat, q) for q in (50, 95, 99))
        return (
            f"| {self.name} | {n} | {n / max(self.seconds, 1e-9):.0f} | {p50:.0f} | {p95:.0f} | {p99:.0f} | "
            f"{self.errors} |"
        )


def small_video(path: Path, seconds: float = 3.0) -> bytes:
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=15)
        s.width, s.height, s.pix_fmt = 96, 64, "yuv420p"
        s.codec_context.time_base = Fraction(1, 15)
        rng = np.random.default_rng(0)
        for i in range(int(seconds * 15)):
            f = av.VideoFrame.from_ndarray(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8), format="rgb24")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path.read_bytes()


def prepare(env: dict[str, str], users: int) -> list[str]:
    """Create ``users`` demonstrators with tokens and a few demos each; their tokens."""
    code = f"""
from server.db import session_scope
from server.auth import create_user, issue_token
from server.models import Demo, Role, Task, TokenKind, DemoStatus
with session_scope() as s:
    out = []
    for i in range({users}):
        u = create_user(s, f'load{{i}}', Role.demonstrator, {PASSWORD!r})
        out.append(issue_token(s, u, TokenKind.api)[1])
        for k in range(20):
            s.add(Demo(owner=u, task=Task.push, status=DemoStatus.needs_review, filename=f'v{{k}}.mp4'))
print(' '.join(out))
"""
    return run_child(env, code).split()


def b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


async def run_clients(phase: Phase, clients: int, seconds: float, request) -> None:
    """``clients`` loops calling ``request(client_index, http)`` until ``seconds`` have passed."""
    deadline = time.monotonic() + seconds
    start = time.monotonic()
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(timeout=60, limits=limits) as http:

        async def loop(i: int) -> None:
            while time.monotonic() < deadline:
                t = time.monotonic()
                try:
                    status, ok = await request(i, http)
                except httpx.HTTPError:
                    status, ok = 0, False
                phase.add(status, time.monotonic() - t, ok)

        await asyncio.gather(*(loop(i) for i in range(clients)))
    phase.seconds = time.monotonic() - start


async def bench(base: str, tokens: list[str], clients: int, seconds: float, video: bytes, large_mb: int) -> list[str]:
    auth = [{"Authorization": f"Bearer {t}"} for t in tokens]
    rows = []

    async def demo_list(i, http):
        r = await http.get(f"{base}/api/demos?limit=50", headers=auth[i % len(auth)])
        return r.status_code, r.status_code == 200

    async def health(i, http):
        r = await http.get(f"{base}/api/health")
        return r.status_code, r.status_code in (200, 503) and "database" in r.json()

    async def login(i, http):
        r = await http.post(f"{base}/api/auth/login", json={"username": f"load{i % len(auth)}", "password": PASSWORD})
        return r.status_code, r.status_code == 200

    async def upload(i, http):
        data = video + secrets.token_bytes(16)  # bytes of its own: a new demo each time, not a duplicate
        h = {
            **auth[i % len(auth)],
            "Tus-Resumable": "1.0.0",
            "Content-Type": "application/offset+octet-stream",
            "Upload-Length": str(len(data)),
            "Upload-Metadata": f"task {b64('push')},filename {b64('v.mp4')}",
        }
        r = await http.post(f"{base}/api/uploads", headers=h, content=data)
        return r.status_code, r.status_code == 201 and "X-Demo-Id" in r.headers

    for name, fn in (("demo list", demo_list), ("health", health), ("login", login), ("tus upload (50 kB)", upload)):
        phase = Phase(name)
        await run_clients(phase, clients, seconds, fn)
        rows.append(phase.row())
        print(rows[-1], file=sys.stderr, flush=True)

    # other users' requests alone, then during a login flood, then during a large upload
    others = 4

    async def others_during(name: str, background) -> str:
        phase = Phase(name)
        task = asyncio.create_task(background()) if background else None
        await asyncio.sleep(0.5 if background else 0)
        await run_clients(phase, others, seconds, demo_list)
        if task:
            await task
        return phase.row()

    async def login_flood():
        flood = Phase("flood")
        await run_clients(flood, clients, seconds + 1, login)

    async def wrong_password_flood():
        async def wrong(i, http):
            r = await http.post(
                f"{base}/api/auth/login", json={"username": f"load{i % len(auth)}", "password": "x" * 9}
            )
            return r.status_code, r.status_code in (401, 429)

        flood = Phase("flood")
        await run_clients(flood, clients, seconds + 1, wrong)

    async def large_upload():
        size = large_mb << 20
        h = {
            **auth[0],
            "Tus-Resumable": "1.0.0",
            "Upload-Length": str(size),
            "Upload-Metadata": f"task {b64('push')},filename {b64('big.mp4')}",
        }
        async with httpx.AsyncClient(timeout=600) as http:
            r = await http.post(f"{base}/api/uploads", headers=h)
            url = base + r.headers["Location"]
            chunk = os.urandom(1 << 20)

            async def body():
                for _ in range(large_mb):
                    yield chunk

            t = time.monotonic()
            r = await http.patch(
                url,
                headers={
                    **auth[0],
                    "Tus-Resumable": "1.0.0",
                    "Upload-Offset": "0",
                    "Content-Type": "application/offset+octet-stream",
                },
                content=body(),
            )
            large_upload.result = (r.status_code, time.monotonic() - t)

    large_upload.result = None
    rows.append(await others_during("others' demo list, alone (4 clients)", None))
    rows.append(
        await others_during(f"others' demo list during a login flood ({clients} clients, right passwords)", login_flood)
    )
    rows.append(
        await others_during(
            f"others' demo list during a login flood ({clients} clients, wrong passwords)", wrong_password_flood
        )
    )

    async def upload_then_wait():
        await large_upload()

    phase = Phase(f"others' demo list during a {large_mb} MB upload (sent, hashed, probed)")
    task = asyncio.create_task(upload_then_wait())
    start = time.monotonic()
    async with httpx.AsyncClient(timeout=60) as http:
        while not task.done() and time.monotonic() - start < 300:
            t = time.monotonic()
            r = await http.get(f"{base}/api/demos?limit=50", headers=auth[1])
            phase.add(r.status_code, time.monotonic() - t, r.status_code == 200)
            await asyncio.sleep(0.02)
    await task
    phase.seconds = time.monotonic() - start
    rows.append(phase.row())
    status, took = large_upload.result
    rows.append(
        f"| (the {large_mb} MB upload itself: status {status}, {took:.1f} s) | 1 | | | | | "
        f"{0 if status == 422 or status == 204 else 1} |"
    )
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=32)
    p.add_argument("--seconds", type=float, default=10.0, help="length of each phase")
    p.add_argument("--large-mb", type=int, default=600, help="size of the large upload")
    p.add_argument("--database-url", default=None, help="default: SQLite in a fresh data directory")
    p.add_argument("--broker-url", default=None, help="default: the embedded SQL broker")
    args = p.parse_args(argv)

    data, env = bench_env(
        "demoat-load-",
        args.database_url,
        args.broker_url,
        DEMOAT_SECRET_KEY="load",
        DEMOAT_MAX_OPEN_UPLOADS="100000",
        DEMOAT_MAX_OPEN_UPLOAD_BYTES=str(1 << 40),
    )
    tokens = prepare(env, args.clients)
    video = small_video(data / "clip.mp4")
    with api_server(env, data) as base:
        rows = asyncio.run(bench(base, tokens, args.clients, args.seconds, video, args.large_mb))
    config = configuration(args.database_url, args.broker_url)
    print(f"{config}, {args.clients} clients, {args.seconds:.0f} s per phase, one API process, loopback")
    print()
    print("| phase | requests | req/s | p50 ms | p95 ms | p99 ms | errors |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
