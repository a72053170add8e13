"""The demo list and the review queue at scale: 10,000 demos in PostgreSQL, the API served by
uvicorn, timed over HTTP as the dashboard calls them.

    .venv/bin/python bench/review_list.py --demos 10000 --requests 200

Needs a PostgreSQL server (DEMOAT_BENCH_PG, default postgresql+psycopg://postgres@127.0.0.1:5432);
creates and drops its own database. Prints a Markdown table; docs/benchmarks.md records it.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PG = os.environ.get("DEMOAT_BENCH_PG", "postgresql+psycopg://postgres@127.0.0.1:5432")
DB = f"demoat_bench_list_{os.getpid()}"
os.environ.update(DEMOAT_DATABASE_URL=f"{PG}/{DB}", DEMOAT_DATA_DIR=f"/tmp/{DB}", DEMOAT_LOG_LEVEL="WARNING")

from sqlalchemy import create_engine, insert  # noqa: E402

FLAGS = ["step_outliers", "low_registration", "dark_frames", "motion_blur", "too_short", "rotation_outliers"]


def populate(n: int) -> str:
    from server.auth import create_user, issue_token
    from server.db import session_scope
    from server.migrate import upgrade
    from server.models import Demo, DemoStatus, Review, Role, Task, TokenKind, Verdict

    upgrade()
    rng = random.Random(0)
    with session_scope() as s:
        owners = [create_user(s, f"demonstrator{i}", Role.demonstrator, None) for i in range(40)]
        annotator = create_user(s, "annotator", Role.annotator, None)
        s.flush()
        _, token = issue_token(s, annotator, TokenKind.api)
        owner_ids, annotator_id = [o.id for o in owners], annotator.id
    statuses = [DemoStatus.needs_review] * 5 + [DemoStatus.accepted] * 3 + [DemoStatus.discarded, DemoStatus.processing]
    rows = []
    for i in range(n):
        flags = [
            {"flag": f, "reason": "…", "frames": [rng.randrange(300)]}
            for f in rng.sample(FLAGS, rng.choice([0, 0, 0, 1, 2]))
        ]
        rows.append(
            {
                "owner_id": rng.choice(owner_ids),
                "task": rng.choice([Task.push, Task.stack]),
                "scene": f"room{rng.randrange(16)}",
                "objects": ["cube"],
                "notes": "",
                "status": rng.choice(statuses),
                "filename": f"demo{i}.mp4",
                "size_bytes": 5_000_000,
                "sha256": f"{i:064x}",
                "video": {"codec": "h264", "fps": 30.0, "width": 640, "height": 480},
                "quality": {
                    "metrics": {
                        "frames": 300,
                        "registered": 300 - len(flags),
                        "registered_ratio": 0.99,
                        "reprojection_px": 0.6,
                        "track_length": 9.0,
                    },
                    "flags": flags,
                },
                "flag_count": len(flags),
                "scale": 0.01,
            }
        )
    from server.db import get_engine

    with get_engine().begin() as c:
        for k in range(0, n, 2000):
            c.execute(insert(Demo), rows[k : k + 2000])
        ids = [r[0] for r in c.exec_driver_sql("SELECT id FROM demos WHERE status IN ('accepted', 'discarded')")]
        c.execute(
            insert(Review),
            [
                {
                    "demo_id": d,
                    "reviewer_id": annotator_id,
                    "verdict": Verdict.accept,
                    "reason": "",
                    "comment": "",
                    "flags": [],
                    "seconds": 20.0,
                }
                for d in ids
            ],
        )
        c.exec_driver_sql("ANALYZE")
    return token


def serve() -> str:
    import uvicorn

    from server.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    return f"http://127.0.0.1:{port}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--demos", type=int, default=10_000)
    ap.add_argument("--requests", type=int, default=200)
    args = ap.parse_args()
    import httpx

    admin = create_engine(f"{PG}/postgres", isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.exec_driver_sql(f'CREATE DATABASE "{DB}"')
    try:
        t = time.perf_counter()
        token = populate(args.demos)
        print(
            f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}; "
            f"{args.demos} demos inserted in {time.perf_counter() - t:.1f} s\n"
        )
        base = serve()
        queries = {
            "first page (newest)": "limit=50",
            "waiting for review": "status=needs_review&limit=50",
            "flagged, most flags first": "flagged=true&sort=flags&order=desc&limit=50",
            "one flag": "flag=dark_frames&limit=50",
            "one demonstrator": "owner_id=7&limit=50",
            "task + scene": "task=stack&scene=room3&limit=50",
            "deep page (offset 9000)": "offset=9000&limit=50",
        }
        print("| query | p50 ms | p95 ms | max ms | total rows |\n| --- | --- | --- | --- | --- |")
        with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=30) as c:
            for name, q in queries.items():
                c.get(f"/api/demos?{q}")  # warm up
                times = []
                for _ in range(args.requests):
                    t = time.perf_counter()
                    r = c.get(f"/api/demos?{q}")
                    times.append(1000 * (time.perf_counter() - t))
                    r.raise_for_status()
                times.sort()
                p95 = times[int(0.95 * (len(times) - 1))]
                print(
                    f"| {name} | {statistics.median(times):.1f} | {p95:.1f} | {times[-1]:.1f} | {r.json()['total']} |"
                )
            times = []
            for _ in range(args.requests // 4):
                t = time.perf_counter()
                d = c.post("/api/review/next", json={}).json()["demo"]
                c.post(f"/api/review/{d['id']}/release")
                times.append(1000 * (time.perf_counter() - t))
            times.sort()
            print(
                f"| queue: take + release | {statistics.median(times):.1f} | {times[int(0.95 * (len(times) - 1))]:.1f} "
                f"| {times[-1]:.1f} | — |"
            )
    finally:
        from server.db import get_engine

        get_engine().dispose()
        with admin.connect() as c:
            c.exec_driver_sql(f'DROP DATABASE IF EXISTS "{DB}" WITH (FORCE)')


if __name__ == "__main__":
    main()
