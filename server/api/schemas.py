"""Request and response bodies of the API."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Generic, TypeVar

from pydantic import AliasPath, BaseModel, ConfigDict, Field

from server.models import (
    CalibrationStatus,
    DemoStatus,
    JobKind,
    JobStatus,
    Role,
    StageStatus,
    Task,
    UploadStatus,
    Verdict,
)

T = TypeVar("T")

Username = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class UserOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    username: str
    role: Role
    is_active: bool
    created_at: datetime


class LoginIn(Strict):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class UserCreate(Strict):
    username: str = Username
    role: Role
    password: str | None = Field(default=None, min_length=8, max_length=1024)


class UserUpdate(Strict):
    role: Role | None = None
    is_active: bool | None = None
    password: str | None = Field(default=None, min_length=8, max_length=1024)


class TokenCreate(Strict):
    name: str = Field(default="", max_length=100)


class TokenOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None


class TokenIssued(TokenOut):
    token: str = Field(description="The secret; shown only once")


class StageOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    name: str
    status: StageStatus
    progress: float
    attempts: int
    error: str | None
    started_at: datetime | None
    finished_at: datetime | None


class VerdictOut(BaseModel):
    """The demo's standing verdict, as its demonstrator sees it."""

    verdict: Verdict
    reason: str
    comment: str
    at: datetime


class DemoOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    owner_id: int
    owner: str = Field(validation_alias=AliasPath("owner", "username"))
    task: Task
    scene: str
    objects: list[Any]
    notes: str
    status: DemoStatus
    filename: str
    size_bytes: int | None
    sha256: str | None
    video: dict[str, Any]
    failed_stage: str | None
    failure_reason: str | None
    quality: dict[str, Any]
    scale: float | None
    flag_count: int
    claimed_by_id: int | None
    claimed_at: datetime | None
    verdict: VerdictOut | None
    created_at: datetime
    updated_at: datetime


class DemoDetail(DemoOut):
    stages: list[StageOut]


class ReviewIn(Strict):
    verdict: Verdict
    reason: str = Field(default="", max_length=64, description="required for a discard: GET /api/review/reasons")
    comment: str = Field(default="", max_length=2000)
    seconds: float | None = Field(
        default=None, ge=0, le=86400, description="time spent; default: since the demo was taken from the queue"
    )


class ReviewOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    demo_id: int
    reviewer_id: int
    reviewer: str = Field(validation_alias=AliasPath("reviewer", "username"))
    verdict: Verdict
    reason: str
    comment: str
    flags: list[str]
    seconds: float | None
    created_at: datetime
    undone_at: datetime | None


class JobCreate(Strict):
    kind: JobKind
    params: dict[str, Any] = Field(default_factory=dict)


class JobLogOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    at: datetime
    level: str
    message: str


class JobOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    kind: JobKind
    params: dict[str, Any]
    status: JobStatus
    progress: float
    message: str
    result: dict[str, Any]
    error: str | None
    queue: str
    worker: str | None
    launched_by_id: int | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobDetail(JobOut):
    logs: list[JobLogOut]


class CheckOut(BaseModel):
    ok: bool
    detail: str = ""


class WorkerOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    hostname: str
    queues: list[Any]
    last_seen: datetime


class HealthOut(BaseModel):
    status: str
    database: CheckOut
    broker: CheckOut
    storage: CheckOut
    workers: CheckOut
    live_workers: list[WorkerOut]


class UploadOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: str
    length: int
    offset: int
    meta: dict[str, str]
    status: UploadStatus
    demo_id: int | None
    created_at: datetime
    completed_at: datetime | None


class CalibrationOut(BaseModel):
    """One attempt to calibrate a device; ``params`` are ``camera_model``'s at width × height."""

    model_config = ConfigDict(from_attributes=True)
    id: int
    device_id: int
    status: CalibrationStatus
    message: str
    board: dict[str, Any]
    width: int | None
    height: int | None
    camera_model: str | None
    params: list[float] | None
    rms_px: float | None
    frames_examined: int | None
    frames_with_board: int | None
    frames_used: int | None
    coverage: float | None
    focal_std: float | None
    job_id: int | None
    created_at: datetime
    finished_at: datetime | None


class DeviceOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    width: int
    height: int
    intrinsics: list[float] | None  # PINHOLE fx fy cx cy at width × height
    distortion: list[float] | None  # k1 k2 p1 p2 (OpenCV), from the calibration in use
    mask_key: str | None
    demonstrator: str | None = Field(default=None, validation_alias=AliasPath("demonstrator", "username"))
    calibration: CalibrationOut | None  # the accepted calibration in use, if any
    created_at: datetime
