"""Health checks of the parts the service depends on."""

from __future__ import annotations

from datetime import timedelta

from kombu import Connection
from sqlalchemy import select, text
from sqlalchemy.orm import Session

from server.api.schemas import CheckOut, HealthOut, WorkerOut
from server.models import Worker, utcnow
from server.settings import Settings
from server.storage import get_blob_store


def _check(fn) -> CheckOut:
    try:
        detail = fn() or ""
        return CheckOut(ok=True, detail=detail)
    except Exception as e:
        return CheckOut(ok=False, detail=f"{type(e).__name__}: {e}")


def check_database(db: Session) -> str:
    db.execute(text("SELECT 1"))
    return db.get_bind().dialect.name


def check_broker(broker_url: str) -> str:
    with Connection(broker_url, connect_timeout=2) as conn:
        conn.ensure_connection(max_retries=1, timeout=2)
        if conn.transport.driver_type == "sql":
            # Connecting to the SQL broker is lazy; a query proves its database is usable.
            with conn.SimpleQueue("demoat.health") as q:
                q.qsize()
        return conn.transport.driver_type


def live_workers(db: Session, settings: Settings) -> list[Worker]:
    cutoff = utcnow() - timedelta(seconds=settings.worker_stale_seconds)
    q = select(Worker).where(Worker.stopped_at.is_(None), Worker.last_seen >= cutoff)
    return list(db.execute(q.order_by(Worker.hostname)).scalars())


def health(db: Session, settings: Settings) -> HealthOut:
    database = _check(lambda: check_database(db))
    broker = _check(lambda: check_broker(settings.broker_url))
    storage = _check(lambda: get_blob_store(settings.storage_dir).check())
    workers: list[Worker] = []
    if database.ok:
        try:
            workers = live_workers(db, settings)
        except Exception:
            db.rollback()
    queues = sorted({q for w in workers for q in w.queues})
    worker_check = CheckOut(
        ok=bool(workers),
        detail=f"{len(workers)} live, queues {queues}" if workers else "no live worker",
    )
    ok = all(c.ok for c in (database, broker, storage, worker_check))
    return HealthOut(
        status="ok" if ok else "degraded",
        database=database,
        broker=broker,
        storage=storage,
        workers=worker_check,
        live_workers=[WorkerOut.model_validate(w) for w in workers],
    )
