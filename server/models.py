"""The data model: users and their credentials, demos and their stages, jobs, reviews, workers.

Enumerations are stored as strings with CHECK constraints (``native_enum=False``) so the same
migrations run on SQLite and PostgreSQL and new values need no ``ALTER TYPE``. Later issues add
labels, datasets, models, robots and episodes as their own tables pointing at these.
"""

from __future__ import annotations

import enum
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite hands back naive ones)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value.astimezone(UTC) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}


def _enum(cls: type[enum.Enum], name: str) -> Enum:
    return Enum(
        cls,
        name=name,
        native_enum=False,
        create_constraint=True,
        length=32,
        values_callable=lambda e: [m.value for m in e],
        validate_strings=True,
    )


class Role(str, enum.Enum):
    demonstrator = "demonstrator"
    annotator = "annotator"
    admin = "admin"

    @property
    def rank(self) -> int:
        return ROLE_RANK[self]


# Higher ranks may do everything lower ones may (an admin also annotates and uploads).
ROLE_RANK = {Role.demonstrator: 0, Role.annotator: 1, Role.admin: 2}


class TokenKind(str, enum.Enum):
    session = "session"  # browser login, carried in a cookie
    api = "api"  # Authorization: Bearer, for scripts and phones


class Task(str, enum.Enum):
    push = "push"
    stack = "stack"


class DemoStatus(str, enum.Enum):
    uploading = "uploading"
    uploaded = "uploaded"
    rejected = "rejected"  # could not be a demonstration (bad file); the attempt is kept
    processing = "processing"
    failed = "failed"  # a pipeline stage failed; inputs kept, can be retried
    needs_review = "needs_review"
    accepted = "accepted"
    discarded = "discarded"


class StageStatus(str, enum.Enum):
    pending = "pending"
    running = "running"
    done = "done"
    failed = "failed"
    skipped = "skipped"


class JobKind(str, enum.Enum):
    selftest = "selftest"  # proves the API → broker → worker → database round trip
    process_demo = "process_demo"
    train_fingers = "train_fingers"
    train_policy = "train_policy"
    deploy_policy = "deploy_policy"
    build_dataset = "build_dataset"  # freeze accepted demos into a snapshot
    policy_study = "policy_study"  # a grid of training runs (augmentations, data fractions, seeds)
    calibrate_device = "calibrate_device"  # a device's intrinsics and distortion from a video of the board


class JobStatus(str, enum.Enum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"

    @property
    def finished(self) -> bool:
        return self in (JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled)


class Verdict(str, enum.Enum):
    accept = "accept"
    discard = "discard"


class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[Role] = mapped_column(_enum(Role, "user_role"))
    password_hash: Mapped[str | None] = mapped_column(String(255))
    is_active: Mapped[bool] = mapped_column(default=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    tokens: Mapped[list[AuthToken]] = relationship(back_populates="user", cascade="all, delete-orphan")


class AuthToken(Base):
    """A bearer credential. Only the SHA-256 of the secret is stored."""

    __tablename__ = "auth_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    kind: Mapped[TokenKind] = mapped_column(_enum(TokenKind, "token_kind"))
    name: Mapped[str] = mapped_column(String(100), default="")
    secret_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    last_used_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    user: Mapped[User] = relationship(back_populates="tokens")


class Device(Base):
    """A recording device: one tool and camera, with its static tool mask and, when calibrated,
    its intrinsics. The fingers move with the camera, so one mask serves every video."""

    __tablename__ = "devices"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    # PINHOLE fx fy cx cy at width x height (given, or the accepted calibration's); None: self-calibrate per video
    intrinsics: Mapped[list[Any] | None] = mapped_column(JSON)
    # OpenCV's k1 k2 p1 p2 of the accepted calibration (COLMAP's OPENCV camera); None: no distortion known
    distortion: Mapped[list[Any] | None] = mapped_column(JSON)
    mask_key: Mapped[str | None] = mapped_column(String(500))  # PNG, black = tool
    # the demonstrator who records with it: may calibrate it besides the admins
    demonstrator_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL", name="fk_devices_demonstrator_id")
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    demonstrator: Mapped[User | None] = relationship()
    calibrations: Mapped[list[DeviceCalibration]] = relationship(
        back_populates="device", cascade="all, delete-orphan", order_by="DeviceCalibration.id"
    )

    @property
    def calibration(self) -> DeviceCalibration | None:
        """The calibration in use: the newest accepted one (a refused attempt keeps the previous)."""
        accepted = [c for c in self.calibrations if c.status == CalibrationStatus.accepted]
        return accepted[-1] if accepted else None


class CalibrationStatus(str, enum.Enum):
    queued = "queued"
    running = "running"
    accepted = "accepted"  # in use by the device's reconstructions
    refused = "refused"  # the video could not give a good calibration; message says why
    failed = "failed"  # the job could not run (broker away, worker error)

    @property
    def finished(self) -> bool:
        return self in (CalibrationStatus.accepted, CalibrationStatus.refused, CalibrationStatus.failed)


class DeviceCalibration(Base):
    """One attempt to calibrate a device from a video of the printed board, kept whatever its outcome."""

    __tablename__ = "device_calibrations"

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"), index=True)
    status: Mapped[CalibrationStatus] = mapped_column(
        _enum(CalibrationStatus, "calibration_status"), default=CalibrationStatus.queued
    )
    video_key: Mapped[str] = mapped_column(String(500))
    board: Mapped[dict[str, Any]] = mapped_column(default=dict)  # the board's parameters it expected
    # at the video's frame size: the camera model's params (OPENCV: fx fy cx cy k1 k2 p1 p2)
    width: Mapped[int | None] = mapped_column(Integer)
    height: Mapped[int | None] = mapped_column(Integer)
    camera_model: Mapped[str | None] = mapped_column(String(32))
    params: Mapped[list[Any] | None] = mapped_column(JSON)
    rms_px: Mapped[float | None] = mapped_column(Float)  # RMS reprojection error of the board's corners
    frames_examined: Mapped[int | None] = mapped_column(Integer)
    frames_with_board: Mapped[int | None] = mapped_column(Integer)
    frames_used: Mapped[int | None] = mapped_column(Integer)
    coverage: Mapped[float | None] = mapped_column(Float)  # share of the image the corners reached
    focal_std: Mapped[float | None] = mapped_column(Float)  # relative standard deviation of fx
    message: Mapped[str] = mapped_column(Text, default="")  # why it was refused, or what it ended with
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    device: Mapped[Device] = relationship(back_populates="calibrations")
    created_by: Mapped[User | None] = relationship()


class UploadStatus(str, enum.Enum):
    receiving = "receiving"
    complete = "complete"
    terminated = "terminated"


class Upload(Base):
    """A resumable (tus) upload in progress; its bytes grow under the data directory."""

    __tablename__ = "uploads"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    length: Mapped[int] = mapped_column(BigInteger)
    offset: Mapped[int] = mapped_column(BigInteger, default=0)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    status: Mapped[UploadStatus] = mapped_column(_enum(UploadStatus, "upload_status"), default=UploadStatus.receiving)
    demo_id: Mapped[int | None] = mapped_column(ForeignKey("demos.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)
    completed_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    # One PATCH at a time: a request holds the lease while its body streams (renewed as bytes
    # arrive), so a client's retry gets 409 instead of interleaving its bytes with the first's.
    lease_id: Mapped[str | None] = mapped_column(String(32))
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime())


class Demo(Base):
    """One uploaded demonstration video and what the pipeline made of it."""

    __tablename__ = "demos"

    id: Mapped[int] = mapped_column(primary_key=True)
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    device_id: Mapped[int | None] = mapped_column(
        ForeignKey("devices.id", ondelete="SET NULL", name="fk_demos_device_id")
    )
    task: Mapped[Task] = mapped_column(_enum(Task, "demo_task"))
    scene: Mapped[str] = mapped_column(String(200), default="")
    objects: Mapped[list[Any]] = mapped_column(default=list)
    notes: Mapped[str] = mapped_column(Text, default="")
    status: Mapped[DemoStatus] = mapped_column(_enum(DemoStatus, "demo_status"), default=DemoStatus.uploading)

    filename: Mapped[str] = mapped_column(String(255), default="")
    content_type: Mapped[str] = mapped_column(String(100), default="")
    size_bytes: Mapped[int | None] = mapped_column(BigInteger)
    # SHA-256 of the original bytes: the same video uploaded twice by one owner is the same demo
    # (per owner: another user's identical bytes are their own demo, never a view of this one).
    sha256: Mapped[str | None] = mapped_column(String(64))
    original_key: Mapped[str | None] = mapped_column(String(500))
    video: Mapped[dict[str, Any]] = mapped_column(default=dict)  # probe: codec, fps, size, rotation

    failed_stage: Mapped[str | None] = mapped_column(String(32))
    failure_reason: Mapped[str | None] = mapped_column(Text)
    quality: Mapped[dict[str, Any]] = mapped_column(default=dict)  # metrics and flags
    # len(quality["flags"]), kept as a column so the review queue can serve flagged demos first
    flag_count: Mapped[int] = mapped_column(Integer, default=0)
    scale: Mapped[float | None] = mapped_column(Float)  # per-trajectory translation scale
    # Set while the pipeline's chain waits here because the broker could not be reached; the API's
    # sweeper sends it when the broker is back (nothing is lost), then clears it.
    pipeline_queued_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    # The review queue's lease: who is reviewing this demo now, since when (expires after a while)
    claimed_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL", name="fk_demos_claimed_by_id")
    )
    claimed_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, index=True)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)

    owner: Mapped[User] = relationship(foreign_keys=[owner_id])
    claimed_by: Mapped[User | None] = relationship(foreign_keys=[claimed_by_id])
    device: Mapped[Device | None] = relationship()
    stages: Mapped[list[DemoStage]] = relationship(
        back_populates="demo", cascade="all, delete-orphan", order_by="DemoStage.position"
    )
    reviews: Mapped[list[Review]] = relationship(
        back_populates="demo", cascade="all, delete-orphan", order_by="Review.created_at"
    )

    @property
    def verdict(self) -> dict | None:
        """The standing (latest not undone) verdict, or None."""
        active = [r for r in self.reviews if r.undone_at is None]
        if not active:
            return None
        r = active[-1]
        return {"verdict": r.verdict, "reason": r.reason, "comment": r.comment, "at": r.created_at}

    __table_args__ = (
        Index("ix_demos_status_created", "status", "created_at"),
        Index("ix_demos_queue", "status", "flag_count", "created_at"),
        Index("ix_demos_owner_created", "owner_id", "created_at"),
        Index("ix_demos_task_created", "task", "created_at"),
        UniqueConstraint("owner_id", "sha256", name="uq_demos_owner_sha256"),
    )


class DemoStage(Base):
    """Progress of one pipeline stage of one demo; re-runs skip stages that are done."""

    __tablename__ = "demo_stages"

    id: Mapped[int] = mapped_column(primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demos.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(32))
    position: Mapped[int] = mapped_column(Integer)
    status: Mapped[StageStatus] = mapped_column(_enum(StageStatus, "stage_status"), default=StageStatus.pending)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    outputs: Mapped[dict[str, Any]] = mapped_column(default=dict)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    # Written every few seconds by the task running this stage: a running stage whose beat stops
    # (its worker died) is sent again by the sweeper, whatever the broker's redelivery does.
    beat_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    demo: Mapped[Demo] = relationship(back_populates="stages")

    __table_args__ = (UniqueConstraint("demo_id", "name", name="uq_demo_stage"),)


class Job(Base):
    """A long-running job launched by a person: training, deployment, reprocessing, self-test."""

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[JobKind] = mapped_column(_enum(JobKind, "job_kind"))
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    status: Mapped[JobStatus] = mapped_column(_enum(JobStatus, "job_status"), default=JobStatus.queued, index=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    result: Mapped[dict[str, Any]] = mapped_column(default=dict)
    error: Mapped[str | None] = mapped_column(Text)
    queue: Mapped[str] = mapped_column(String(32), default="cpu")
    celery_task_id: Mapped[str | None] = mapped_column(String(64))
    worker: Mapped[str | None] = mapped_column(String(200))
    launched_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    launched_by: Mapped[User | None] = relationship()
    logs: Mapped[list[JobLog]] = relationship(back_populates="job", cascade="all, delete-orphan", order_by="JobLog.id")


class JobLog(Base):
    __tablename__ = "job_logs"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    level: Mapped[str] = mapped_column(String(10), default="info")
    message: Mapped[str] = mapped_column(Text)

    job: Mapped[Job] = relationship(back_populates="logs")


class Review(Base):
    """An annotator's verdict on a demo. Never deleted: undo marks it, so the audit trail stays."""

    __tablename__ = "reviews"

    id: Mapped[int] = mapped_column(primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demos.id", ondelete="CASCADE"), index=True)
    reviewer_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    verdict: Mapped[Verdict] = mapped_column(_enum(Verdict, "review_verdict"))
    reason: Mapped[str] = mapped_column(String(64), default="")
    comment: Mapped[str] = mapped_column(Text, default="")
    # flags the demo carried when judged, so discard rates by flag survive later re-processing
    flags: Mapped[list[Any]] = mapped_column(default=list)
    # seconds from taking the demo off the queue (or opening it) to the verdict
    seconds: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, index=True)
    undone_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    demo: Mapped[Demo] = relationship(back_populates="reviews")
    reviewer: Mapped[User] = relationship()


class Visibility(str, enum.Enum):
    visible = "visible"
    occluded = "occluded"
    out_of_frame = "out_of_frame"


class FingerLabel(Base):
    """An annotator's fingertip label on one sampled frame of one demo (the latest wins)."""

    __tablename__ = "finger_labels"

    id: Mapped[int] = mapped_column(primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demos.id", ondelete="CASCADE"), index=True)
    frame: Mapped[int] = mapped_column(Integer)  # index into the demo's frames.json
    # [{"u": px, "v": px, "visibility": "visible"|"occluded"|"out_of_frame"}] for left, right tip,
    # in full-resolution frame pixels
    tips: Mapped[list[Any]] = mapped_column(default=list)
    gripper: Mapped[int | None] = mapped_column(Integer)  # 1 closed, 0 open, None: from the distance
    labelled_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    source: Mapped[str] = mapped_column(String(16), default="human")  # human | import
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)

    demo: Mapped[Demo] = relationship()
    labelled_by: Mapped[User | None] = relationship()

    __table_args__ = (UniqueConstraint("demo_id", "frame", name="uq_finger_label_frame"),)


class ModelStatus(str, enum.Enum):
    trained = "trained"  # made by a job, waiting for an admin
    accepted = "accepted"  # may be used by the pipeline (the newest accepted one is)
    rejected = "rejected"


class FingerModel(Base):
    """A versioned fingertip detector made by a training job."""

    __tablename__ = "finger_models"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(Integer, unique=True)
    status: Mapped[ModelStatus] = mapped_column(_enum(ModelStatus, "model_status"), default=ModelStatus.trained)
    key: Mapped[str] = mapped_column(String(500))  # blob key of the weights
    metrics: Mapped[dict[str, Any]] = mapped_column(default=dict)
    n_labels: Mapped[int] = mapped_column(Integer, default=0)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    accepted_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    accepted_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))


class Worker(Base):
    """A Celery worker's heartbeat, so health can count live workers with any broker."""

    __tablename__ = "workers"

    hostname: Mapped[str] = mapped_column(String(200), primary_key=True)
    queues: Mapped[list[Any]] = mapped_column(default=list)
    pid: Mapped[int | None] = mapped_column(Integer)
    started_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    last_seen: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    stopped_at: Mapped[datetime | None] = mapped_column(UTCDateTime())


class DatasetStatus(str, enum.Enum):
    building = "building"
    ready = "ready"
    failed = "failed"


class Dataset(Base):
    """An immutable, versioned snapshot of accepted demos (policy/snapshot.py's folder format,
    stored under ``key`` in the blob store), with its selection, splits and content hash."""

    __tablename__ = "datasets"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(Integer, unique=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    task: Mapped[Task] = mapped_column(_enum(Task, "dataset_task"))
    status: Mapped[DatasetStatus] = mapped_column(
        _enum(DatasetStatus, "dataset_status"), default=DatasetStatus.building
    )
    selection: Mapped[dict[str, Any]] = mapped_column(default=dict)  # which accepted demos
    splits: Mapped[dict[str, Any]] = mapped_column(default=dict)  # the protocol: held-out scenes/objects, seed
    counts: Mapped[dict[str, Any]] = mapped_column(default=dict)  # episodes and steps per split, scene, object
    content_hash: Mapped[str | None] = mapped_column(String(64))
    key: Mapped[str | None] = mapped_column(String(500))  # blob prefix of the snapshot folder
    size_bytes: Mapped[int | None] = mapped_column(BigInteger)
    error: Mapped[str | None] = mapped_column(Text)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    created_by: Mapped[User | None] = relationship()


class Policy(Base):
    """A versioned behaviour-cloning policy made by a training job: a checkpoint folder (config,
    safetensors weights, normalisation) under ``key`` in the blob store."""

    __tablename__ = "policies"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(Integer, unique=True)
    status: Mapped[ModelStatus] = mapped_column(_enum(ModelStatus, "policy_status"), default=ModelStatus.trained)
    task: Mapped[Task] = mapped_column(_enum(Task, "policy_task"))
    model: Mapped[str] = mapped_column(String(64))
    dataset_id: Mapped[int | None] = mapped_column(ForeignKey("datasets.id", ondelete="SET NULL"))
    key: Mapped[str] = mapped_column(String(500))  # blob prefix of the checkpoint folder
    archive_sha256: Mapped[str | None] = mapped_column(String(64))  # of policies/v<version>.tar
    config: Mapped[dict[str, Any]] = mapped_column(default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(default=dict)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    accepted_at: Mapped[datetime | None] = mapped_column(UTCDateTime())
    accepted_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))

    dataset: Mapped[Dataset | None] = relationship()


class Robot(Base):
    """A robot controller service (robot/service.py) registered with the main server."""

    __tablename__ = "robots"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    url: Mapped[str] = mapped_column(String(500))
    driver: Mapped[str] = mapped_column(String(32))  # sim, sim-xarm7, xarm7
    token: Mapped[str] = mapped_column(String(200))  # the controller's bearer token (it moves hardware)
    status: Mapped[dict[str, Any]] = mapped_column(default=dict)  # the controller's last /status answer
    last_seen: Mapped[datetime | None] = mapped_column(UTCDateTime())
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class EvaluationEpisode(Base):
    """One closed-loop episode of a deployment job: outcome, and its record in the blob store."""

    __tablename__ = "evaluation_episodes"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    policy_id: Mapped[int | None] = mapped_column(ForeignKey("policies.id", ondelete="SET NULL"))
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robots.id", ondelete="SET NULL"))
    task: Mapped[Task] = mapped_column(_enum(Task, "episode_task"))
    split: Mapped[str] = mapped_column(String(32), default="")
    seed: Mapped[int | None] = mapped_column(Integer)
    index: Mapped[int] = mapped_column(Integer, default=0)  # its place in the job's episode list
    outcome: Mapped[str] = mapped_column(String(32), default="")  # success, max_steps, estop, watchdog, fault…
    success: Mapped[bool | None] = mapped_column()  # None until an operator marks a real robot's episode
    steps: Mapped[int] = mapped_column(Integer, default=0)
    key: Mapped[str | None] = mapped_column(String(500))  # blob prefix of the episode folder
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)
    operator_note: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
