"""Sending work to Celery by task name: the API never imports the tasks themselves."""

from __future__ import annotations

from sqlalchemy.orm import Session

from server.models import Job, JobKind, JobStatus, User, utcnow
from workers.celery_app import TASK_QUEUES, app

JOB_TASKS = {
    JobKind.selftest: "demoat.selftest",
    JobKind.process_demo: "demoat.process_demo",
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
