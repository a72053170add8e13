"""DemoAT HTTP service: API, pages, auth, database models, storage, settings and CLI.

This package never imports torch, pycolmap or mujoco; it enqueues Celery tasks by name.
"""
