"""Sending work to Celery by task name: the API never imports the tasks themselves."""

from __future__ import annotations

from celery import chain
from sqlalchemy.orm import Session

from server.models import Demo, DemoStatus, Job, JobKind, JobStatus, StageStatus, User, utcnow
from workers.celery_app import CPU_QUEUE, TASK_QUEUES, app

JOB_TASKS = {
    JobKind.selftest: "demoat.selftest",
    JobKind.train_fingers: "demoat.train_fingers",
    JobKind.train_policy: "demoat.train_policy",
    JobKind.deploy_policy: "demoat.deploy_policy",
}


class BrokerUnavailable(RuntimeError):
    pass


def launch_job(db: Session, kind: JobKind, params: dict, user: User | None) -> Job:
    """Record a job and send its task; the row is committed before the message exists."""
    task = JOB_TASKS[kind]
    job = Job(kind=kind, params=params, launched_by=user, queue=TASK_QUEUES[task])
    db.add(job)
    db.commit()
    try:
        result = app.send_task(task, args=[job.id], queue=job.queue, retry=False)
    except Exception as e:
        job.status = JobStatus.failed
        job.error = f"could not reach the broker: {e}"
        job.finished_at = utcnow()
        db.commit()
        raise BrokerUnavailable(job.error) from e
    job.celery_task_id = result.id
    db.commit()
    return job


def start_pipeline(db: Session, demo: Demo) -> None:
    """Send the demo's unfinished stages as one chain of immutable signatures.

    Each stage is idempotent and skips itself when done, so starting again (a retry) resumes
    where it failed. If the broker is away the demo says so and can be retried later.
    """
    todo = [s.name for s in demo.stages if s.status not in (StageStatus.done, StageStatus.skipped)]
    if not todo:
        return
    sigs = [app.signature("demoat.stage", args=(demo.id, name), immutable=True, queue=CPU_QUEUE) for name in todo]
    try:
        chain(*sigs).apply_async(retry=False)
    except Exception as e:
        demo.status = DemoStatus.failed
        demo.failed_stage = todo[0]
        demo.failure_reason = f"could not reach the broker: {e}"
        db.commit()
        raise BrokerUnavailable(demo.failure_reason) from e


def retry_pipeline(db: Session, demo: Demo) -> list[str]:
    """Failed or interrupted stages back to pending, then start again; returns their names."""
    names = []
    for s in demo.stages:
        if s.status in (StageStatus.failed, StageStatus.running):
            s.status, s.progress, s.error = StageStatus.pending, 0.0, None
            names.append(s.name)
    demo.status = DemoStatus.processing
    demo.failed_stage = demo.failure_reason = None
    db.commit()
    start_pipeline(db, demo)
    return names
