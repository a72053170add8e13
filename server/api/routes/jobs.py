"""Jobs: launch, follow, cancel. Admins only (training and robot jobs are theirs)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status
from sqlalchemy import func, select

from server.api.deps import AdminUser, SessionDep
from server.api.schemas import JobCreate, JobDetail, JobOut, Page
from server.models import Job, JobKind, JobLog, JobStatus, utcnow
from server.queue import BrokerUnavailable, launch_job

router = APIRouter(prefix="/api/jobs", tags=["jobs"])

# Kinds whose worker side exists; the others arrive with their issues.
LAUNCHABLE = {
    JobKind.selftest,
    JobKind.train_fingers,
    JobKind.train_policy,
    JobKind.deploy_policy,
    JobKind.policy_study,
}


@router.get("", response_model=Page[JobOut])
def list_jobs(
    admin: AdminUser,
    db: SessionDep,
    kind: JobKind | None = None,
    status_: Annotated[JobStatus | None, Query(alias="status")] = None,
    limit: int = 50,
    offset: int = 0,
) -> dict:
    limit, offset = max(1, min(limit, 500)), max(0, offset)
    q = select(Job)
    if kind is not None:
        q = q.where(Job.kind == kind)
    if status_ is not None:
        q = q.where(Job.status == status_)
    total = db.scalar(select(func.count()).select_from(q.subquery()))
    rows = db.execute(q.order_by(Job.id.desc()).limit(limit).offset(offset)).scalars()
    return {"items": list(rows), "total": total, "limit": limit, "offset": offset}


@router.post("", response_model=JobOut, status_code=status.HTTP_201_CREATED)
def create_job(body: JobCreate, admin: AdminUser, db: SessionDep) -> Job:
    if body.kind not in LAUNCHABLE:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"Jobs of kind {body.kind.value!r} cannot be launched here (uploads start the pipeline, "
            "POST /api/datasets builds datasets); launchable: " + ", ".join(sorted(k.value for k in LAUNCHABLE)),
        )
    params = body.params
    if body.kind == JobKind.train_fingers:
        from server.labels import TrainParamsError, train_params

        try:
            params = train_params(db, params)
        except TrainParamsError as e:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    if body.kind == JobKind.train_policy:
        params = _train_policy_params(db, params)
    if body.kind == JobKind.deploy_policy:
        params = _deploy_params(db, params)
    if body.kind == JobKind.policy_study:
        params = _study_params(db, params)
    try:
        return launch_job(db, body.kind, params, admin)
    except BrokerUnavailable as e:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e


@router.get("/{job_id}", response_model=JobDetail)
def get_job(job_id: int, admin: AdminUser, db: SessionDep) -> Job:
    job = db.get(Job, job_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    return job


@router.post("/{job_id}/cancel", response_model=JobOut)
def cancel_job(job_id: int, admin: AdminUser, db: SessionDep) -> Job:
    job = db.get(Job, job_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No job {job_id}")
    if job.status.finished:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Job {job_id} already {job.status.value}")
    job.status = JobStatus.cancelled
    job.finished_at = utcnow()
    db.add(JobLog(job_id=job.id, message=f"cancelled by {admin.username}"))
    db.commit()
    return job


def _train_policy_params(db, params: dict, check=None) -> dict:
    """Known model and augmentations, sane numbers, and a dataset that is ready (422 otherwise)."""
    from core.training import TrainingParamsError, check_train_params
    from server.models import Dataset, DatasetStatus

    try:
        params = (check or check_train_params)(params)
    except TrainingParamsError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    ds = db.get(Dataset, params["dataset_id"])
    if ds is None:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"No dataset {params['dataset_id']}")
    if ds.status != DatasetStatus.ready:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"Dataset {ds.id} is {ds.status.value}, not ready to train on" + (f": {ds.error}" if ds.error else ""),
        )
    return params


def _deploy_params(db, params: dict) -> dict:
    """Known fields, and a policy and robot that can run now: 422 for the request, 409 for the robot's
    state (offline, disarmed, faulted, e-stopped, busy, another task)."""
    from server.evaluations import DeploymentError, check_deploy_params, check_ensemble, ensemble_members, preflight
    from server.models import Policy, Robot
    from server.robot_client import RobotClient, RobotRefused, RobotUnavailable

    try:
        params = check_deploy_params(params)
    except DeploymentError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    policy = db.query(Policy).filter_by(version=params["policy_version"]).one_or_none()
    robot = db.get(Robot, params["robot_id"])
    if policy is None or robot is None:
        what = f"policy version {params['policy_version']}" if policy is None else f"robot {params['robot_id']}"
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"No {what}")
    try:
        check_ensemble(policy, ensemble_members(db, params["ensemble_with"]), params["ensemble_with"])
    except DeploymentError as e:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(e)) from e
    try:
        robot_status = RobotClient(robot.url, robot.token, timeout_s=3.0).status()
    except (RobotUnavailable, RobotRefused) as e:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Robot {robot.name} is offline: {e}") from e
    try:
        preflight(policy, robot, robot_status)
    except DeploymentError as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e
    return params


def _study_params(db, params: dict) -> dict:
    """A grid that can run: known augmentations, fractions and seeds, a ready dataset."""
    from core.training import check_study_params

    return _train_policy_params(db, params, check_study_params)
