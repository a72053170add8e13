"""The one place that writes job status: queued → running → succeeded | failed | cancelled.

Tasks receive a :class:`JobReporter` to report progress and log lines; the wrapper records the
start, the result and any failure. Cancellation is cooperative and broker-independent: the API
marks the job cancelled and the next progress report stops the task.
"""

from __future__ import annotations

import socket
import traceback
from typing import Any

import structlog
from sqlalchemy import select

from server.db import session_scope
from server.models import Job, JobLog, JobStatus, utcnow

log = structlog.get_logger(__name__)


class JobCancelled(Exception):
    pass


class JobReporter:
    def __init__(self, job_id: int) -> None:
        self.job_id = job_id

    def progress(self, fraction: float, message: str | None = None) -> None:
        with session_scope() as s:
            job = s.get(Job, self.job_id)
            if job is None or job.status == JobStatus.cancelled:
                raise JobCancelled(f"job {self.job_id} was cancelled")
            job.progress = max(0.0, min(1.0, float(fraction)))
            if message is not None:
                job.message = message

    def log(self, message: str, level: str = "info") -> None:
        with session_scope() as s:
            s.add(JobLog(job_id=self.job_id, level=level, message=message))


def start_job(job_id: int, celery_task_id: str | None) -> dict[str, Any] | None:
    """Mark the job running; return its params, or None when there is nothing to run."""
    with session_scope() as s:
        job = s.execute(select(Job).where(Job.id == job_id).with_for_update()).scalar_one_or_none()
        if job is None:
            log.warning("job.missing", job_id=job_id)
            return None
        if job.status.finished:
            # A redelivered message for a finished job: idempotent, nothing to do.
            return None
        job.status = JobStatus.running
        job.started_at = job.started_at or utcnow()
        job.celery_task_id = celery_task_id or job.celery_task_id
        job.worker = socket.gethostname()
        s.add(JobLog(job_id=job_id, message=f"started on {job.worker}"))
        return dict(job.params)


def finish_job(job_id: int, result: dict[str, Any]) -> None:
    with session_scope() as s:
        job = s.get(Job, job_id)
        if job is None or job.status.finished:
            return
        job.status = JobStatus.succeeded
        job.progress = 1.0
        job.result = result
        job.finished_at = utcnow()
        s.add(JobLog(job_id=job_id, message="succeeded"))


def fail_job(job_id: int, exc: BaseException) -> None:
    with session_scope() as s:
        job = s.get(Job, job_id)
        if job is None:
            return
        if isinstance(exc, JobCancelled):
            job.finished_at = job.finished_at or utcnow()
            s.add(JobLog(job_id=job_id, message="stopped: cancelled"))
            return
        job.status = JobStatus.failed
        job.error = f"{type(exc).__name__}: {exc}"
        job.finished_at = utcnow()
        tb = "".join(traceback.format_exception(exc)[-5:])
        s.add(JobLog(job_id=job_id, level="error", message=tb))
