"""The demo pipeline: probe → frames → reconstruct → fingers → actions → quality.

Stages are plain functions over a local workspace folder (``workers.pipeline.stages``); the
Celery task runs them for a stored demo (``workers.pipeline.service``) and ``demoat reconstruct``
runs them offline (``workers.pipeline.offline``).
"""
