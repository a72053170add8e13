"""One settings object, read from ``DEMOAT_*`` environment variables and an optional ``.env``.

The defaults are the embedded ones: everything lives under one data directory (SQLite database,
SQLite-backed Celery broker, local blob store), so ``demoat up`` needs no server installed.
"""

from __future__ import annotations

import os
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from server.robot_hosts import DEFAULT_ROBOT_HOSTS, RobotHosts


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DEMOAT_", env_file=".env", extra="ignore")

    data_dir: Path = Path("demoat-data")
    database_url: str = ""
    broker_url: str = ""
    result_backend: str = ""
    storage_dir: Path | None = None
    public_base_url: str = "http://127.0.0.1:8000"
    secret_key: str = ""

    # Request body limits. Uploads have their own, larger one.
    max_request_bytes: int = 1 * 1024 * 1024
    max_upload_bytes: int = 2 * 1024 * 1024 * 1024

    # What can be a demonstration
    min_video_seconds: float = 2.0
    max_video_seconds: float = 600.0
    video_codecs: tuple[str, ...] = ("h264", "hevc", "vp9", "av1", "mpeg4", "vp8", "prores")
    # Pipeline options; unset: workers.pipeline.options.PipelineOptions's defaults (10 frames per
    # second sampled; SIFT on frames at their own size; COLMAP's incremental mapper)
    frames_fps: float | None = None
    sift_upsample: bool | None = None
    sfm_mapper: Literal["incremental", "global"] | None = None
    # Fingertip detector for the fingers stage (``demoat fingers train``); none: the stage is skipped
    finger_model: Path | None = None

    session_hours: float = 24 * 7
    # A worker whose heartbeat is older than this is not counted as live.
    worker_stale_seconds: float = 30.0
    worker_heartbeat_seconds: float = 5.0
    log_json: bool = True
    log_level: str = "INFO"

    # Celery limits: the longest task (training) bounds the visibility timeout.
    task_time_limit_s: int = Field(default=6 * 3600)
    task_soft_time_limit_s: int = Field(default=6 * 3600 - 60)

    # Service hardening (issue 11). Publishing to the broker waits at most this long: a broker that
    # is down or hung never holds a request; the chain stays queued and the sweeper sends it later.
    broker_timeout_s: float = 3.0
    # A prefix for every Redis key of the broker: deployments (or test runs) sharing one Redis
    # database stay apart
    broker_key_prefix: str = ""
    # The API's sweeper: queued chains, running stages whose task stopped beating, expired uploads
    sweep_interval_s: float = 15.0
    stage_stale_seconds: float = 90.0
    # tus uploads: per-user quotas on open uploads and their reserved bytes; abandoned uploads expire
    max_open_uploads: int = 10
    max_open_upload_bytes: int = 8 * 1024 * 1024 * 1024
    upload_expiry_hours: float = 24.0
    # Login throttling: failures per account and per address within the window before a 429
    login_window_s: float = 900.0
    login_max_failures_per_account: int = 5
    login_max_failures_per_address: int = 20
    # 3D views per annotator (admins may always open one: the oldest view is closed for them)
    max_viewers_per_user: int = 3
    max_viewers: int = 16  # private viser servers per API process
    # The robot controllers the server will call (server/robot_hosts.py): addresses, networks, host
    # names, *.domains; comma-separated in the environment. Default: loopback and private networks
    robot_hosts: Annotated[tuple[str, ...], NoDecode] = DEFAULT_ROBOT_HOSTS

    @field_validator("robot_hosts", mode="before")
    @classmethod
    def _split_robot_hosts(cls, v):
        entries = tuple(e.strip() for e in v.split(",")) if isinstance(v, str) else tuple(v)
        RobotHosts.parse(entries)  # a malformed entry stops the start with its name
        return tuple(e for e in entries if e)

    @model_validator(mode="after")
    def _fill_embedded_defaults(self) -> Settings:
        data = self.data_dir.expanduser().resolve()
        self.data_dir = data
        if not self.database_url:
            self.database_url = f"sqlite:///{data / 'demoat.sqlite'}"
        if not self.broker_url:
            self.broker_url = f"sqla+sqlite:///{data / 'broker.sqlite'}"
        if not self.result_backend:
            if self.broker_url.startswith("redis"):
                self.result_backend = self.broker_url
            else:
                self.result_backend = f"db+sqlite:///{data / 'results.sqlite'}"
        if self.storage_dir is None:
            self.storage_dir = data / "blobs"
        return self

    @property
    def upload_dir(self) -> Path:
        """Partial uploads, outside the blob store until they are complete and checked."""
        return self.data_dir / "uploads"

    @property
    def work_dir(self) -> Path:
        """Scratch space for pipeline stages on this machine."""
        return self.data_dir / "work"

    @property
    def is_embedded(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def cookie_secure(self) -> bool:
        return self.public_base_url.startswith("https://")

    def resolved_secret_key(self) -> str:
        """The configured secret, or one generated once and kept in the data directory."""
        if self.secret_key:
            return self.secret_key
        path = self.data_dir / "secret_key"
        if not path.exists():
            self.data_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(secrets.token_urlsafe(48))
        return path.read_text().strip()


@lru_cache
def get_settings() -> Settings:
    return Settings()
