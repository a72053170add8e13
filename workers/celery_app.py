"""The Celery app, one configuration shared by the API (which only sends tasks by name) and workers.

Importing this module is cheap: it loads no task modules, so the API never imports the pipeline's
heavy dependencies. Workers load ``workers.tasks`` through ``include``.
"""

from __future__ import annotations

from celery import Celery
from celery.signals import setup_logging
from kombu import Queue

from server.logs import configure_logging
from server.settings import Settings, get_settings

CPU_QUEUE = "cpu"  # pipeline stages, self-tests
GPU_QUEUE = "gpu"  # training

# Task names are part of the contract between API and workers: the API sends by name.
TASK_QUEUES = {
    "demoat.selftest": CPU_QUEUE,
    "demoat.stage": CPU_QUEUE,
    "demoat.train_fingers": GPU_QUEUE,
    "demoat.train_policy": GPU_QUEUE,
    "demoat.deploy_policy": CPU_QUEUE,
    "demoat.build_dataset": CPU_QUEUE,
    "demoat.policy_study": GPU_QUEUE,
    "demoat.calibrate_device": CPU_QUEUE,
}


def celery_config(settings: Settings) -> dict:
    # A message not acknowledged within the visibility timeout is redelivered (Redis and SQL
    # transports), so it must outlast the longest task or a long training job would run twice.
    visibility = settings.task_time_limit_s + 3600
    if settings.broker_url.startswith(("sqla+", "sqlalchemy+")):
        # kombu's SQL transport hands its options to create_engine() and has no visibility
        # timeout: unacknowledged messages are restored when a worker shuts down cleanly, not
        # after a crash. Crash redelivery needs Redis (production and the test suite).
        transport_options: dict = {}
    else:
        # Socket timeouts: a hung Redis (SIGSTOP, a full network buffer) fails a publish or a
        # result write in seconds instead of hanging the caller for minutes.
        transport_options = {"visibility_timeout": visibility, "socket_timeout": 10, "socket_connect_timeout": 3}
        if settings.broker_key_prefix:
            transport_options["global_keyprefix"] = settings.broker_key_prefix
    return {
        "broker_url": settings.broker_url,
        "result_backend": settings.result_backend,
        "task_queues": [Queue(CPU_QUEUE), Queue(GPU_QUEUE)],
        "task_default_queue": CPU_QUEUE,
        "task_routes": {name: {"queue": q} for name, q in TASK_QUEUES.items()},
        # Acknowledge after the task ran, and requeue when the worker process dies mid-task:
        # tasks are idempotent, so a redelivery completes the work instead of losing it.
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "worker_prefetch_multiplier": 1,
        "task_time_limit": settings.task_time_limit_s,
        "task_soft_time_limit": settings.task_soft_time_limit_s,
        "broker_transport_options": transport_options,
        "result_expires": 7 * 24 * 3600,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "broker_connection_retry_on_startup": True,
        "broker_connection_timeout": 3,
        "redis_socket_timeout": 10,
        "redis_socket_connect_timeout": 3,
        "worker_hijack_root_logger": False,
        "worker_send_task_events": False,
        "task_track_started": True,
        "enable_utc": True,
    }


def make_celery(settings: Settings | None = None) -> Celery:
    settings = settings or get_settings()
    app = Celery("demoat", include=["workers.tasks"])
    app.conf.update(celery_config(settings))
    return app


app = make_celery()


@setup_logging.connect
def _worker_logging(**_kw) -> None:
    # Workers log like the API: structured JSON lines (Celery leaves the root logger alone).
    settings = get_settings()
    configure_logging(settings.log_level, settings.log_json)
