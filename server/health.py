"""Health checks of the parts the service depends on."""

from __future__ import annotations

from datetime import timedelta
from functools import lru_cache

from kombu import Connection
from sqlalchemy import create_engine, select, text
from sqlalchemy.orm import Session
from sqlalchemy.pool import NullPool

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


def check_broker(broker_url: str, timeout: float = 2.0) -> str:
    """Reach the broker within ``timeout`` seconds, opening nothing that outlives the call.

    Redis: a PING on a fresh connection with socket timeouts (a hung Redis fails in seconds).
    The SQL broker: a query on its database through an engine without a pool (kombu's SQL
    transport kept a session per health call and ran out of connections after about 20).
    """
    if broker_url.startswith(("redis://", "rediss://", "unix://")):
        import redis

        client = redis.Redis.from_url(
            broker_url,
            socket_timeout=timeout,
            socket_connect_timeout=timeout,
            retry_on_timeout=False,
            single_connection_client=True,
        )
        try:
            client.ping()
        finally:
            client.close()
        return "redis"
    if broker_url.startswith(("sqla+", "sqlalchemy+")):
        engine = _sql_broker_engine(broker_url.split("+", 1)[1], timeout)
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        return "sql"
    with Connection(broker_url, connect_timeout=timeout) as conn:  # pragma: no cover - other brokers
        conn.ensure_connection(max_retries=1, timeout=timeout)
        return conn.transport.driver_type


@lru_cache(maxsize=4)
def _sql_broker_engine(url: str, timeout: float):
    args = {"timeout": timeout} if url.startswith("sqlite") else {"connect_timeout": max(1, int(timeout))}
    return create_engine(url, poolclass=NullPool, connect_args=args)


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
