"""Worker heartbeats in the database, so health counts live workers whatever the broker.

(Celery's remote-control ping needs a broker with fanout; the embedded SQL broker has none.)
"""

from __future__ import annotations

import os
import threading

import structlog
from celery.signals import worker_ready, worker_shutdown

from server.db import session_scope
from server.models import Worker, utcnow
from server.settings import get_settings

log = structlog.get_logger(__name__)
_stop = threading.Event()


def beat(hostname: str, queues: list[str]) -> None:
    with session_scope() as s:
        w = s.get(Worker, hostname)
        if w is None:
            s.add(Worker(hostname=hostname, queues=queues, pid=os.getpid()))
        else:
            w.queues, w.pid, w.last_seen, w.stopped_at = queues, os.getpid(), utcnow(), None


def _loop(hostname: str, queues: list[str], every: float) -> None:
    while not _stop.wait(every):
        try:
            beat(hostname, queues)
        except Exception as e:  # the database may be briefly away; keep beating
            log.warning("worker.heartbeat_failed", error=str(e))


@worker_ready.connect
def _on_ready(sender=None, **_kw) -> None:
    hostname = sender.hostname
    queues = sorted(q.name for q in sender.app.amqp.queues.consume_from.values())
    beat(hostname, queues)
    log.info("worker.ready", hostname=hostname, queues=queues)
    every = get_settings().worker_heartbeat_seconds
    threading.Thread(target=_loop, args=(hostname, queues, every), daemon=True).start()


@worker_shutdown.connect
def _on_shutdown(sender=None, **_kw) -> None:
    _stop.set()
    try:
        with session_scope() as s:
            w = s.get(Worker, sender.hostname)
            if w is not None:
                w.stopped_at = utcnow()
    except Exception as e:
        log.warning("worker.shutdown_record_failed", error=str(e))


class StageBeat:
    """While a stage task runs, write its ``beat_at`` every few seconds (``run_stage`` writes the
    first when it marks the stage running).

    A running stage whose beats stop had its worker die under it; the API's sweeper re-queues it
    (server/queue.py), on any broker and long before a visibility timeout.
    """

    def __init__(self, demo_id: int, name: str, every: float | None = None) -> None:
        self.demo_id, self.name = demo_id, name
        self.every = every or get_settings().worker_heartbeat_seconds
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _beat(self) -> None:
        from sqlalchemy import update

        from server.models import DemoStage, StageStatus

        with session_scope() as s:  # a running stage only: a pending one's beat means a hand-off
            s.execute(
                update(DemoStage)
                .where(
                    DemoStage.demo_id == self.demo_id,
                    DemoStage.name == self.name,
                    DemoStage.status == StageStatus.running,
                )
                .values(beat_at=utcnow())
            )

    def _loop(self) -> None:
        while not self._stop.wait(self.every):
            try:
                self._beat()
            except Exception as e:  # the database may be briefly away; keep beating
                log.warning("stage.heartbeat_failed", demo_id=self.demo_id, stage=self.name, error=str(e))

    def __enter__(self) -> StageBeat:
        self._beat()
        self._thread = threading.Thread(target=self._loop, daemon=True, name=f"beat-{self.demo_id}-{self.name}")
        self._thread.start()
        return self

    def __exit__(self, *_exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
