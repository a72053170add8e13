"""Celery tasks: thin wrappers that record job status and call plain functions."""

from __future__ import annotations

import time
from typing import Any

import redis.exceptions
import sqlalchemy.exc
from celery import Task
from celery.signals import worker_process_init

from workers import heartbeat  # noqa: F401  (connects the worker signals)
from workers import selftest as selftest_stage
from workers.celery_app import app
from workers.jobs import JobReporter, fail_job, finish_job, start_job

# Only these are worth a retry: the work itself is deterministic, so anything else would fail again.
TRANSIENT_ERRORS = (
    sqlalchemy.exc.OperationalError,
    sqlalchemy.exc.InterfaceError,
    redis.exceptions.ConnectionError,
    ConnectionError,
    TimeoutError,
)


@worker_process_init.connect
def _fresh_connections(**_kw) -> None:
    """A forked pool process must not share the parent's database connections (the parent keeps
    using them for heartbeats): drop the inherited pool without closing the parent's sockets."""
    from server.db import get_engine

    get_engine().dispose(close=False)


class JobTask(Task):
    autoretry_for = TRANSIENT_ERRORS
    retry_backoff = 2
    retry_backoff_max = 60
    retry_jitter = True
    max_retries = 5


def run_job(task: Task, job_id: int, work) -> dict[str, Any] | None:
    params = start_job(job_id, task.request.id)
    if params is None:
        return None
    try:
        result = work(params, JobReporter(job_id))
    except TRANSIENT_ERRORS as exc:
        if task.request.retries >= task.max_retries:
            fail_job(job_id, exc)  # out of retries: this one is final
        raise  # autoretry_for schedules the retry
    except BaseException as exc:
        fail_job(job_id, exc)
        raise
    finish_job(job_id, result)
    return result


@app.task(name="demoat.selftest", bind=True, base=JobTask)
def selftest(self: Task, job_id: int) -> dict[str, Any] | None:
    return run_job(self, job_id, selftest_stage.run)


class StageTask(JobTask):
    def on_success(self, retval, task_id, args, kwargs) -> None:
        """Celery calls this after it sent the chain's next stage: the hand-off is done. (Should
        it fail, the beat stays and the sweeper sends the next stage again; the copy that finds
        it running stops there.)"""
        from workers.pipeline.service import handed_off

        demo_id, name = (args[0], args[1]) if len(args) >= 2 else (kwargs["demo_id"], kwargs["name"])
        for attempt in range(3):
            try:
                handed_off(demo_id, name)
                return
            except TRANSIENT_ERRORS:
                if attempt == 2:
                    raise
                time.sleep(0.5 * (attempt + 1))


@app.task(name="demoat.stage", bind=True, base=StageTask)
def stage(self: Task, demo_id: int, name: str) -> str:
    """One pipeline stage of one demo (chained by the API as immutable signatures)."""
    from workers.pipeline.service import RUNNING_ELSEWHERE, beating_elsewhere, run_stage

    if beating_elsewhere(demo_id, name):  # before this task beats: a duplicate chain's copy
        self.request.chain = None  # the live chain carries on from that stage
        return RUNNING_ELSEWHERE
    with heartbeat.StageBeat(demo_id, name):  # a stage whose beats stop is re-queued by the API
        return run_stage(demo_id, name)


@app.task(name="demoat.train_fingers", bind=True, base=JobTask)
def train_fingers(self: Task, job_id: int) -> dict[str, Any] | None:
    """Train a fingertip detector on the database's labels; records a new FingerModel version."""
    from workers.fingers.job import run

    return run_job(self, job_id, run)


@app.task(name="demoat.build_dataset", bind=True, base=JobTask)
def build_dataset(self: Task, job_id: int) -> dict[str, Any] | None:
    """Freeze the accepted demos a Dataset row selects into its snapshot."""
    from workers.datasets.job import run

    return run_job(self, job_id, run)


@app.task(name="demoat.train_policy", bind=True, base=JobTask)
def train_policy(self: Task, job_id: int) -> dict[str, Any] | None:
    """Train a policy on a dataset; resumes from the run's last checkpoint when redelivered."""
    from workers.training import run

    return run_job(self, job_id, run)


@app.task(name="demoat.deploy_policy", bind=True, base=JobTask)
def deploy_policy(self: Task, job_id: int) -> dict[str, Any] | None:
    """Run a policy on a robot controller for N episodes, each recorded (resumes after a redelivery)."""
    from workers.deployment import run

    return run_job(self, job_id, run)


@app.task(name="demoat.policy_study", bind=True, base=JobTask)
def policy_study(self: Task, job_id: int) -> dict[str, Any] | None:
    """A grid of training runs (augmentations × fractions × seeds); finished runs survive a redelivery."""
    from workers.study import run

    return run_job(self, job_id, run)


@app.task(name="demoat.calibrate_device", bind=True, base=JobTask)
def calibrate_device(self: Task, job_id: int) -> dict[str, Any] | None:
    """A device's intrinsics and distortion from a video of the printed board (accepted or refused)."""
    from workers.devices.job import run

    return run_job(self, job_id, run)
