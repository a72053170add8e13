"""Celery workers and the pipeline stages they call.

Stages are plain functions over paths and arrays; ``workers.tasks`` is the only module that knows
Celery tasks, and ``workers.jobs`` is the one place that writes job status.
"""
