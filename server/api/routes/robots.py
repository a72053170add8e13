"""Robots: controller services (``demoat robot serve``) registered with the main server, their live
status, arming, the e-stop, the live camera; and the closed-loop episodes of deployment jobs.

Deploy with ``POST /api/jobs {"kind": "deploy_policy", "params": {"policy_version": 3, "robot_id": 1,
"episodes": 50, "split": "heldout"}}``: refused at once when the robot is offline, disarmed,
faulted, e-stopped or busy, or does another task than the policy. ``"ensemble_with": [4, 5]`` runs
other versions trained on the same dataset with it as one policy (their mean action each step).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, status
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from core.evaluation import MILESTONE
from server.api.deps import AdminUser, SessionDep, SettingsDep
from server.api.routes.viewer import ViewerOut, viewer_out
from server.api.schemas import Strict
from server.evaluations import (
    EpisodeRecordMissing,
    deployed_max_steps,
    episode_failure_mode,
    episode_timeline,
    evaluation_summary,
    results_table,
)
from server.models import EvaluationEpisode, Job, Robot, utcnow
from server.robot_client import RobotClient, RobotRefused, RobotUnavailable
from server.robot_hosts import RobotHostRefused
from server.storage import BlobNotFound, LocalBlobStore, get_blob_store
from server.viewer import THUMB_PX, ViewerBusy, registry

router = APIRouter(prefix="/api/robots", tags=["robots"])
episodes_router = APIRouter(tags=["robots"])
DRIVERS = ("sim", "sim-xarm7", "xarm7")
EPISODE_FILES = {
    "summary.json": "application/json",
    "steps.jsonl": "application/x-ndjson",
    "events.json": "application/json",
    "trajectory.txt": "text/plain",
    "video.mp4": "video/mp4",
}


class RobotCreate(Strict):
    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")
    url: str = Field(min_length=8, max_length=500, pattern=r"^https?://")
    driver: str = Field(pattern="^(sim|sim-xarm7|xarm7)$")
    token: str = Field(min_length=8, max_length=200)


class RobotOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    url: str
    driver: str
    status: dict[str, Any]
    online: bool = False
    last_seen: datetime | None
    created_at: datetime


class Operator(Strict):
    operator: str | None = Field(default=None, max_length=100)


def _get(db, robot_id: int) -> Robot:
    r = db.get(Robot, robot_id)
    if r is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No robot {robot_id}")
    return r


def _refresh(db, robot: Robot) -> dict:
    """Ask the controller for its status now; a silent one is reported offline (not an error)."""
    out = RobotOut.model_validate(robot).model_dump()
    try:
        st = RobotClient(robot.url, robot.token, timeout_s=2.0).status()
    except (RobotUnavailable, RobotRefused) as e:
        out.update(online=False, status={**robot.status, "error": str(e)})
        return out
    robot.status, robot.last_seen = st, utcnow()
    db.commit()
    out.update(online=True, status=st, last_seen=robot.last_seen)
    return out


@router.post("", response_model=RobotOut, status_code=status.HTTP_201_CREATED)
def register_robot(body: RobotCreate, admin: AdminUser, db: SessionDep) -> dict:
    """Register a controller by its URL and token; it must answer now, with the driver named. Its
    host must be one DEMOAT_ROBOT_HOSTS allows (by default loopback and private networks)."""
    if db.scalar(select(Robot.id).where(Robot.name == body.name)):
        raise HTTPException(status.HTTP_409_CONFLICT, f"A robot named {body.name!r} is registered already")
    client = RobotClient(body.url, body.token, timeout_s=3.0)
    try:
        client.check_host()  # before any request: a host outside DEMOAT_ROBOT_HOSTS is never called
    except RobotHostRefused as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"Cannot register {body.name}: {e}") from e
    try:
        st = client.status()
    except (RobotUnavailable, RobotRefused) as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"Cannot register {body.name}: {e}") from e
    if st.get("driver") != body.driver:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"The controller at {body.url} runs the {st.get('driver')!r} driver, not {body.driver!r}",
        )
    robot = Robot(
        name=body.name, url=body.url.rstrip("/"), driver=body.driver, token=body.token, status=st, last_seen=utcnow()
    )
    db.add(robot)
    db.commit()
    return {**RobotOut.model_validate(robot).model_dump(), "online": True}


@router.get("", response_model=list[RobotOut])
def list_robots(admin: AdminUser, db: SessionDep) -> list[dict]:
    """Every robot with its status asked now (offline ones say why)."""
    return [_refresh(db, r) for r in db.scalars(select(Robot).order_by(Robot.id))]


@router.get("/{robot_id}", response_model=RobotOut)
def get_robot(robot_id: int, admin: AdminUser, db: SessionDep) -> dict:
    return _refresh(db, _get(db, robot_id))


@router.delete("/{robot_id}", status_code=status.HTTP_204_NO_CONTENT)
def remove_robot(robot_id: int, admin: AdminUser, db: SessionDep) -> None:
    db.delete(_get(db, robot_id))
    db.commit()


def _command(db, robot_id: int, admin, what: str, body: Operator | None) -> dict:
    robot = _get(db, robot_id)
    operator = (body.operator if body else None) or admin.username
    client = RobotClient(robot.url, robot.token)
    try:
        getattr(client, what)(operator)
    except RobotUnavailable as e:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e
    except RobotRefused as e:
        raise HTTPException(status.HTTP_409_CONFLICT, e.detail) from e
    return _refresh(db, robot)


@router.post("/{robot_id}/arm", response_model=RobotOut)
def arm_robot(robot_id: int, admin: AdminUser, db: SessionDep, body: Operator | None = None) -> dict:
    """An operator arms the robot: nothing moves before."""
    return _command(db, robot_id, admin, "arm", body)


@router.post("/{robot_id}/disarm", response_model=RobotOut)
def disarm_robot(robot_id: int, admin: AdminUser, db: SessionDep, body: Operator | None = None) -> dict:
    return _command(db, robot_id, admin, "disarm", body)


@router.post("/{robot_id}/estop", response_model=RobotOut)
def estop_robot(robot_id: int, admin: AdminUser, db: SessionDep, body: Operator | None = None) -> dict:
    """Stop the robot now (the controller stops within one control period and disarms)."""
    return _command(db, robot_id, admin, "estop", body)


@router.post("/{robot_id}/reset", response_model=RobotOut)
def reset_robot(robot_id: int, admin: AdminUser, db: SessionDep, body: Operator | None = None) -> dict:
    """Release an e-stop or clear a fault; the robot stays disarmed."""
    return _command(db, robot_id, admin, "reset", body)


@router.get("/{robot_id}/camera.jpg", response_class=Response)
def robot_camera(robot_id: int, admin: AdminUser, db: SessionDep) -> Response:
    """The live camera: the frame the policy last saw during an episode, else a fresh one."""
    robot = _get(db, robot_id)
    try:
        data = RobotClient(robot.url, robot.token, timeout_s=3.0).camera_jpeg()
    except (RobotUnavailable, RobotRefused) as e:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e
    return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store"})


class EpisodeOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    job_id: int | None
    policy_id: int | None
    robot_id: int | None
    task: str
    split: str
    seed: int | None
    index: int
    outcome: str
    success: bool | None
    steps: int
    summary: dict[str, Any]
    operator_note: str
    created_at: datetime


class EpisodeMark(Strict):
    success: bool
    note: str = Field(default="", max_length=2000)  # the failure's reason, when it failed


@episodes_router.get("/api/evaluations")
def evaluations(admin: AdminUser, db: SessionDep, task: str | None = None) -> dict:
    """The paper's table from every deployment that ran: per job, its policy (model, augmentations,
    data fraction, offline BC-MSE against random actions) beside its closed-loop success and the
    task's partial success (push: reached the object; stack: grasped it), with Wilson 95 %
    intervals. ``task`` (push or stack) keeps that task's rows."""
    if task is not None and task not in MILESTONE:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, f"task must be one of {', '.join(MILESTONE)}, not {task!r}"
        )
    return {"items": results_table(db, task), "milestones": MILESTONE}


@episodes_router.get("/api/jobs/{job_id}/episodes")
def job_episodes(job_id: int, admin: AdminUser, db: SessionDep) -> dict:
    """A deployment job's episodes, each with how it failed where the simulator judged it
    (``failure_mode``), and its success rate with a Wilson 95 % interval."""
    job = db.get(Job, job_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    eps = db.scalars(
        select(EvaluationEpisode).where(EvaluationEpisode.job_id == job_id).order_by(EvaluationEpisode.index)
    )
    max_steps = deployed_max_steps(job)
    items = [
        {**EpisodeOut.model_validate(e).model_dump(), "failure_mode": episode_failure_mode(e, max_steps)} for e in eps
    ]
    return {"items": items, **evaluation_summary(db, job_id)}


def _episode(db, episode_id: int) -> EvaluationEpisode:
    e = db.get(EvaluationEpisode, episode_id)
    if e is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No evaluation episode {episode_id}")
    return e


@episodes_router.post("/api/evaluation-episodes/{episode_id}/mark", response_model=EpisodeOut)
def mark_episode(episode_id: int, body: EpisodeMark, admin: AdminUser, db: SessionDep) -> EvaluationEpisode:
    """On a real robot the operator judges each episode: success, or failure with its reason."""
    e = _episode(db, episode_id)
    e.success, e.operator_note = body.success, body.note
    db.commit()
    return e


@episodes_router.get("/api/evaluation-episodes/{episode_id}/files/{name}", response_class=Response)
def episode_file(episode_id: int, name: str, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> Response:
    """One file of the episode's record: summary.json, steps.jsonl, events.json, trajectory.txt, video.mp4."""
    e = _episode(db, episode_id)
    if name not in EPISODE_FILES:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No file {name!r}; an episode has {', '.join(EPISODE_FILES)}")
    store, key = get_blob_store(settings.storage_dir), f"{e.key}/{name}"
    if isinstance(store, LocalBlobStore) and store.exists(key):  # from disk, with byte ranges: the video seeks
        return FileResponse(store.path(key), media_type=EPISODE_FILES[name])
    try:
        data = store.read_bytes(key)
    except BlobNotFound as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Episode {episode_id} has no {name}") from exc
    return Response(data, media_type=EPISODE_FILES[name])


@episodes_router.post(
    "/api/evaluation-episodes/{episode_id}/viewer", response_model=ViewerOut, status_code=status.HTTP_201_CREATED
)
def open_episode_viewer(episode_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> dict:
    """The episode in the demos' 3D view: the measured tool path, a frustum per control step with the
    camera's frame, clipped or refused steps in red. Embed ``url``; ``/api/viewer/{sid}`` as for demos."""
    e = _episode(db, episode_id)
    store = get_blob_store(settings.storage_dir)
    try:
        if not e.key:
            raise EpisodeRecordMissing("this episode has no record in the store")
        timeline, thumbnails = episode_timeline(store, e.key, THUMB_PX)
        return viewer_out(registry.open_episode(store, e.id, timeline, thumbnails, admin.id))
    except EpisodeRecordMissing as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Episode {episode_id}: {exc}") from exc
    except ViewerBusy as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(exc)) from exc


@episodes_router.get("/api/jobs/{job_id}/episodes/lerobot.tar", response_class=Response)
def job_episodes_lerobot(job_id: int, admin: AdminUser, db: SessionDep, settings: SettingsDep) -> Response:
    """The deployment's episodes in the LeRobot dataset v3.0 layout, with ``next.success`` (a tar)."""
    if db.get(Job, job_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    try:
        data = get_blob_store(settings.storage_dir).read_bytes(f"evaluations/job{job_id}/lerobot.tar")
    except BlobNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"Job {job_id} has no exported episodes (yet)") from e
    return Response(
        data,
        media_type="application/x-tar",
        headers={"Content-Disposition": f'attachment; filename="evaluation-job{job_id}.tar"'},
    )
