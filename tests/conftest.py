"""Fixtures every test may use, none of which needs a service: simulated videos and a processed
episode. The environment is set here, before any DemoAT module is imported, because settings, the
database engine and the Celery app are read once per process; the tests under ``tests/service``
create the database it names (their conftest). Set DEMOAT_TEST_PG (a server URL without a
database) or DEMOAT_TEST_REDIS to point elsewhere.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from tests.helpers import ARTIFACTS, PG_SERVER, REDIS_DB, REDIS_SERVER, TEST_DB

DATA_DIR = Path(tempfile.mkdtemp(prefix="demoat-test-"))

os.environ.update(
    DEMOAT_DATA_DIR=str(DATA_DIR),
    DEMOAT_DATABASE_URL=f"{PG_SERVER}/{TEST_DB}",
    DEMOAT_BROKER_URL=f"{REDIS_SERVER}/{REDIS_DB}",
    DEMOAT_RESULT_BACKEND=f"{REDIS_SERVER}/{REDIS_DB}",
    DEMOAT_SECRET_KEY="test-secret",
    DEMOAT_WORKER_HEARTBEAT_SECONDS="1",
    DEMOAT_WORKER_STALE_SECONDS="10",
    DEMOAT_LOG_JSON="true",
)


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def sim_videos(tmp_path_factory):
    """Small simulated demonstrations, recorded once per test session."""
    from sim.record import EpisodeConfig, record_episode

    root = tmp_path_factory.mktemp("sim-videos")
    out = {}
    for name, cfg in {
        "push": EpisodeConfig(task="push", seed=31, width=320, height=240),
        "stack": EpisodeConfig(task="stack", seed=32, width=320, height=240),
    }.items():
        record_episode(cfg, root / name)
        out[name] = root / name
    return out


@pytest.fixture(scope="session")
def processed_episode(sim_videos, tmp_path_factory):
    """The pipeline's workspace for one simulated push episode, run once per session, on one thread:
    the same reconstruction every run (several threads' vary with the machine's load; a clean clip's
    median rotation error went from 0.5° alone to 1.1° beside a training run)."""
    from workers.pipeline.offline import run_offline
    from workers.pipeline.options import PipelineOptions

    ws = tmp_path_factory.mktemp("processed") / "push"
    mask = sim_videos["push"] / "tool_mask.png"
    run_offline(sim_videos["push"] / "video.mp4", ws, PipelineOptions(threads=1), mask=mask)
    return ws
