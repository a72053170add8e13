"""Sending work to Celery by task name: the API never imports the tasks themselves.

Publishing never holds a request for long: it runs on a small pool of threads and is waited for
at most ``broker_timeout_s`` (a broker that refuses connections fails fast; one that hangs is given
up on). A demo whose chain could not be sent stays ``processing`` with ``pipeline_queued_at`` set,
and :func:`sweep` (run by the API every few seconds) sends it when the broker is back. The same
sweeper re-queues a running stage whose task stopped beating: its worker died, and neither broker
would redeliver it in time (the SQL broker never does; Redis only after the visibility timeout).
It also sends a stage whose predecessor's worker died between finishing and sending it (the
hand-off beat the predecessor left was never cleared).
"""

from __future__ import annotations

import concurrent.futures
import threading
import time
from datetime import timedelta

import structlog
from celery import chain
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.models import Demo, DemoStage, DemoStatus, Job, JobKind, JobStatus, StageStatus, User, utcnow
from server.settings import get_settings
from workers.celery_app import CPU_QUEUE, TASK_QUEUES, app

log = structlog.get_logger(__name__)

JOB_TASKS = {
    JobKind.selftest: "demoat.selftest",
    JobKind.train_fingers: "demoat.train_fingers",
    JobKind.train_policy: "demoat.train_policy",
    JobKind.deploy_policy: "demoat.deploy_policy",
    JobKind.build_dataset: "demoat.build_dataset",
    JobKind.policy_study: "demoat.policy_study",
    JobKind.calibrate_device: "demoat.calibrate_device",
}

# A few threads: a hung broker ties each up only until the transport's socket timeout.
_publisher = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="demoat-publish")
# Demos whose chain is being published by this process now: the sweeper leaves them alone, so a
# publish that outlives its caller's wait (and then succeeds) is never doubled by a resend.
_inflight: set[int] = set()
_inflight_lock = threading.Lock()


class BrokerUnavailable(RuntimeError):
    pass


def _send(send, timeout: float):
    """Connect with one retry and a deadline, then publish on that connection (kombu's default
    channel would retry connecting for ever); never publish once the deadline has passed."""
    deadline = time.monotonic() + timeout
    with app.connection_for_write() as conn:
        conn.ensure_connection(max_retries=1, interval_start=0.2, interval_step=0.5, timeout=timeout)
        if time.monotonic() > deadline:
            raise TimeoutError(f"the broker did not answer within {timeout:.0f} s")
        return send(conn)


def publish(send, timeout: float | None = None, on_late_result=None):
    """Run ``send(connection)`` (a Celery publish) on the publisher threads; wait at most
    ``timeout`` seconds. ``on_late_result(ok)`` learns how a publish that outlived the wait ended."""
    timeout = get_settings().broker_timeout_s if timeout is None else timeout
    future = _publisher.submit(_send, send, timeout)
    try:
        return future.result(timeout=timeout)
    except concurrent.futures.TimeoutError as e:
        if on_late_result is not None:
            future.add_done_callback(lambda f: on_late_result(f.exception() is None))
        raise BrokerUnavailable(f"the broker did not answer within {timeout:.0f} s") from e
    except Exception as e:
        raise BrokerUnavailable(f"{type(e).__name__}: {e}") from e


def launch_job(db: Session, kind: JobKind, params: dict, user: User | None) -> Job:
    """Record a job and send its task; the row is committed before the message exists."""
    task = JOB_TASKS[kind]
    job = Job(kind=kind, params=params, launched_by=user, queue=TASK_QUEUES[task])
    db.add(job)
    db.commit()
    try:
        result = publish(lambda conn: app.send_task(task, args=[job.id], queue=job.queue, retry=False, connection=conn))
    except BrokerUnavailable as e:
        job.status = JobStatus.failed
        job.error = f"could not reach the broker: {e}"
        job.finished_at = utcnow()
        db.commit()
        raise BrokerUnavailable(job.error) from e
    job.celery_task_id = result.id
    db.commit()
    return job


def _mark_queued(demo_id: int, queued: bool) -> None:
    from server.db import get_sessionmaker

    with get_sessionmaker()() as db:
        db.execute(update(Demo).where(Demo.id == demo_id).values(pipeline_queued_at=utcnow() if queued else None))
        db.commit()


def start_pipeline(db: Session, demo: Demo) -> None:
    """Send the demo's unfinished stages as one chain of immutable signatures.

    Each stage is idempotent and skips itself when done, so starting again (a retry) resumes
    where it failed. If the broker is away the chain stays queued here (``pipeline_queued_at``)
    and the sweeper sends it later; BrokerUnavailable says so to callers that want to know.
    """
    todo = [s.name for s in demo.stages if s.status not in (StageStatus.done, StageStatus.skipped)]
    if not todo:
        return
    demo_id = demo.id
    with _inflight_lock:
        if demo_id in _inflight:
            raise BrokerUnavailable("queued: a publish of this demo's chain is still in progress")
        _inflight.add(demo_id)
    sigs = [app.signature("demoat.stage", args=(demo_id, name), immutable=True, queue=CPU_QUEUE) for name in todo]

    def late(ok: bool) -> None:
        try:
            _mark_queued(demo_id, not ok)
        finally:
            with _inflight_lock:
                _inflight.discard(demo_id)

    late_watch = False
    try:
        publish(lambda conn: chain(*sigs).apply_async(retry=False, connection=conn), on_late_result=late)
    except BrokerUnavailable as e:
        late_watch = "did not answer" in str(e)
        demo.pipeline_queued_at = demo.pipeline_queued_at or utcnow()
        db.commit()
        log.warning("pipeline.queued", demo_id=demo_id, error=str(e))
        raise BrokerUnavailable(f"queued: the broker is unreachable ({e}); it is sent when the broker is back") from e
    finally:
        if not late_watch:
            with _inflight_lock:
                _inflight.discard(demo_id)
    if demo.pipeline_queued_at is not None:
        demo.pipeline_queued_at = None
        db.commit()


def retry_pipeline(db: Session, demo: Demo) -> list[str]:
    """Failed or interrupted stages back to pending, then start again; returns their names."""
    names = []
    for s in demo.stages:
        if s.status in (StageStatus.failed, StageStatus.running):
            s.status, s.progress, s.error, s.beat_at = StageStatus.pending, 0.0, None, None
            names.append(s.name)
        elif s.status == StageStatus.pending:
            s.beat_at = None  # an old hand-off beat: this start sends the chain itself
    demo.status = DemoStatus.processing
    demo.failed_stage = demo.failure_reason = None
    db.commit()
    start_pipeline(db, demo)
    return names


def _send_queued(db: Session, limit: int = 50) -> int:
    # queued a publish's time ago at least: one another API process is sending now is left to it
    settled = utcnow() - timedelta(seconds=get_settings().broker_timeout_s)
    q = select(Demo).where(
        Demo.pipeline_queued_at.is_not(None),
        Demo.pipeline_queued_at < settled,
        Demo.status == DemoStatus.processing,
    )
    sent = 0
    for demo in db.execute(q.order_by(Demo.pipeline_queued_at).limit(limit)).scalars():
        if demo.id in _inflight:
            continue
        # a claim (several API processes sweep): the stamp moves on, so the others wait again
        claimed = db.execute(
            update(Demo)
            .where(Demo.id == demo.id, Demo.pipeline_queued_at == demo.pipeline_queued_at)
            .values(pipeline_queued_at=utcnow())
        ).rowcount
        db.commit()
        if not claimed:
            continue
        db.refresh(demo)
        try:
            start_pipeline(db, demo)
        except BrokerUnavailable:
            break  # still away: try again at the next sweep
        sent += 1
    return sent


def claim_stale_stages(db: Session, stale_s: float) -> list[int]:
    """Stages whose beat stopped ``stale_s`` ago: a running one (its worker died mid-stage) or a
    pending one still holding the hand-off beat its predecessor left (the worker died before
    Celery sent it: ``workers.pipeline.service``). Each goes back to pending, its demo queued
    (``pipeline_queued_at``) in the same transaction, so the chain goes out even if this process
    stops before :func:`_requeue_stale_stages` sends it. Returns the demos claimed."""
    cutoff = utcnow() - timedelta(seconds=stale_s)
    beating = (StageStatus.running, StageStatus.pending)
    stale = db.execute(
        select(DemoStage.id, DemoStage.demo_id, DemoStage.status)
        .join(Demo, Demo.id == DemoStage.demo_id)
        .where(
            DemoStage.status.in_(beating),
            DemoStage.beat_at.is_not(None),
            DemoStage.beat_at < cutoff,
            Demo.status == DemoStatus.processing,
        )
    ).all()
    demo_ids = set()
    for stage_id, demo_id, status in stale:
        why = "its worker stopped" if status == StageStatus.running else "its worker stopped before sending it"
        # a claim: only one sweeper (of several API processes) resets each stage
        claimed = db.execute(
            update(DemoStage)
            .where(DemoStage.id == stage_id, DemoStage.status == status, DemoStage.beat_at < cutoff)
            .values(status=StageStatus.pending, progress=0.0, beat_at=None, error=f"{why}; sent again")
        ).rowcount
        if claimed:  # queued now: other sweepers leave it to this one for a publish's time
            db.execute(update(Demo).where(Demo.id == demo_id).values(pipeline_queued_at=utcnow()))
            demo_ids.add(demo_id)
        db.commit()
    return sorted(demo_ids)


def _requeue_stale_stages(db: Session, stale_s: float) -> int:
    """Claim the stale stages (:func:`claim_stale_stages`) and send their demos' chains again."""
    demo_ids = claim_stale_stages(db, stale_s)
    for demo_id in demo_ids:
        demo = db.get(Demo, demo_id)
        if demo is None:
            continue
        log.warning("pipeline.stage_requeued", demo_id=demo_id)
        try:
            start_pipeline(db, demo)
        except BrokerUnavailable:
            pass  # still queued: sent by a later sweep
    return len(demo_ids)


def sweep(db: Session) -> dict[str, int]:
    """One pass of the API's sweeper (see the module docstring)."""
    settings = get_settings()
    return {"requeued": _requeue_stale_stages(db, settings.stage_stale_seconds), "sent": _send_queued(db)}


def sweep_once() -> dict[str, int]:
    """One sweep with its own session: queued chains, stale stages, expired uploads."""
    from server.db import get_sessionmaker
    from server.uploads import expire_uploads

    with get_sessionmaker()() as db:
        out = sweep(db)
        out["expired_uploads"] = expire_uploads(db, get_settings())
    return out


async def sweeper_loop() -> None:
    """The API's background sweeper (started by the app's lifespan), every ``sweep_interval_s``."""
    import asyncio

    from starlette.concurrency import run_in_threadpool

    while True:
        await asyncio.sleep(get_settings().sweep_interval_s)
        try:
            done = await run_in_threadpool(sweep_once)
            if any(done.values()):
                log.info("sweeper.pass", **done)
        except Exception as e:  # the database may be away for a moment: try again next time
            log.warning("sweeper.failed", error=f"{type(e).__name__}: {e}")
