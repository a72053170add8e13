"""The ``deploy_policy`` job: run policy vN on robot R for N episodes of a task, and keep each.

The job drives the robot controller service over HTTP (``server/robot_client.py``; the controller
runs the loop itself: camera → the checkpoint's preprocessing → policy → safety → driver). For each
episode it sends the policy as a signed archive link with its sha256 (the controller fetches and
caches it), the seed from the split's fixed list (simulation), and asks about the episode every
second — which keeps the controller's lease, so if this job dies the robot stops by itself. A
finished episode's record (summary, steps, events, trajectory, video) is copied to the blob store
under ``evaluations/job<id>/<k>/`` with an ``EvaluationEpisode`` row; the job's result holds the
success rate with its Wilson 95 % interval. A cancel stops the running episode on the robot.

With ``ensemble_with`` (other versions trained on the same dataset), the controller gets every
version's archive as one ensemble policy (``policy.ensemble``: their mean action each step); the
episodes are counted under ``policy_version``, and the results table names the others beside it.
"""

from __future__ import annotations

import io
import shutil
import tarfile
from pathlib import Path

from core.evaluation import seed_list
from server.db import session_scope
from server.evaluations import (
    DeploymentError,
    check_deploy_params,
    check_ensemble,
    ensemble_members,
    evaluation_summary,
    preflight,
)
from server.models import EvaluationEpisode, Policy, Robot, utcnow
from server.registry import archive_url
from server.robot_client import RobotClient, RobotRefused, RobotUnavailable
from server.settings import get_settings
from server.storage import get_blob_store

RECORD_FILES = ("summary.json", "steps.jsonl", "events.json", "trajectory.txt", "video.mp4")
POLL_S = 1.0


def run(params: dict, reporter) -> dict:
    params = check_deploy_params(params)
    settings = get_settings()
    store = get_blob_store(settings.storage_dir)
    with session_scope() as db:
        policy = db.query(Policy).filter_by(version=params["policy_version"]).one_or_none()
        robot = db.get(Robot, params["robot_id"])
        if policy is None or robot is None:
            preflight(policy, robot, {})
        client = RobotClient(robot.url, robot.token)
        members = ensemble_members(db, params["ensemble_with"])
        check_ensemble(policy, members, params["ensemble_with"])
        refs = [
            {
                "kind": "checkpoint",
                "url": archive_url(settings, p, base_url=params["registry_url"]),
                "sha256": p.archive_sha256,
            }
            for p in [policy, *members]
        ]
        policy_ref = refs[0] if len(refs) == 1 else {"kind": "ensemble", "members": refs}
        policy_ref = {**policy_ref, "test_crops": params["test_crops"]}
        policy_id, robot_id, task, robot_name = policy.id, robot.id, policy.task.value, robot.name
        try:
            status = client.status()
        except RobotUnavailable as e:
            raise DeploymentError(str(e)) from e
        preflight(policy, robot, status)
    seeds = seed_list(params["split"], params["seed_offset"] + params["episodes"])[params["seed_offset"] :]
    done = _episodes_done(reporter.job_id)
    for k, seed in enumerate(seeds):
        if k in done:
            continue  # a redelivered job keeps the episodes it already recorded
        request = {
            "policy": policy_ref,
            "task": task,
            "seed": seed,
            "split": params["split"],
            "max_steps": params["max_steps"],
            "mode": params["mode"],
            "rate_hz": params["rate_hz"],
            "step_length_m": params["step_length_m"],
            "min_step_norm": params.get("min_step_norm"),
            "record_video": True,
        }
        view = _run_episode(client, request, reporter, k, len(seeds))
        _record(store, client, view, reporter.job_id, k, seed, params["split"], task, policy_id, robot_id)
        done.add(k)
    with session_scope() as db:
        summary = evaluation_summary(db, reporter.job_id)
    reporter.progress(0.99, "exporting the episodes (LeRobot v3.0)")
    _export(store, reporter.job_id, task, params["rate_hz"], settings.work_dir)
    names = " + ".join(f"v{v}" for v in [params["policy_version"], *params["ensemble_with"]])
    reporter.log(
        f"policy {names} on {robot_name}: {summary['successes']}/{summary['episodes']} "
        f"succeeded ({100 * summary['success_rate']:.0f} %, 95 % CI {100 * summary['ci95'][0]:.0f}–"
        f"{100 * summary['ci95'][1]:.0f} %)"
    )
    return summary


def _run_episode(client: RobotClient, request: dict, reporter, k: int, n: int) -> dict:
    def progress(view: dict) -> None:  # raises JobCancelled: the client stops the episode
        reporter.progress(
            (k + min(1.0, view.get("step", 0) / max(1, view.get("max_steps") or 1))) / n,
            f"episode {k + 1}/{n}: step {view.get('step', 0)}",
        )

    try:
        return client.run_episode(request, POLL_S, progress)
    except RobotRefused as e:
        raise DeploymentError(f"the robot refused episode {k + 1}: {e.detail}") from e
    except RobotUnavailable as e:
        raise DeploymentError(str(e)) from e


def _record(
    store,
    client: RobotClient,
    view: dict,
    job_id: int,
    k: int,
    seed: int,
    split: str,
    task: str,
    policy_id: int,
    robot_id: int,
) -> None:
    prefix = f"evaluations/job{job_id}/{k:04d}"
    for name in RECORD_FILES:
        try:
            store.put(f"{prefix}/{name}", client.episode_file(view["id"], name))
        except RobotRefused:
            pass  # e.g. no video when recording was off
    result = view.get("result") or {}
    with session_scope() as db:
        db.add(
            EvaluationEpisode(
                job_id=job_id,
                policy_id=policy_id,
                robot_id=robot_id,
                task=task,
                split=split,
                seed=seed,
                index=k,
                outcome=str(result.get("outcome") or view.get("state")),
                success=result.get("success"),
                steps=int(result.get("steps") or view.get("step") or 0),
                key=prefix,
                summary={
                    key: result.get(key)
                    for key in (
                        "outcome",
                        "success",
                        "milestones",
                        "steps",
                        "clipped_steps",
                        "elapsed_s",
                        "achieved_rate_hz",
                        "step_length_m",
                        "latency",
                        "events",
                    )
                },
                created_at=utcnow(),
            )
        )


def _export(store, job_id: int, task: str, fps: float, work: Path) -> None:
    """The job's episodes in the LeRobot layout with ``next.success``: ``evaluations/job<id>/lerobot.tar``."""
    from workers.datasets.evaluations import export_evaluations

    root = work / "evaluations" / f"job{job_id}"
    shutil.rmtree(root, ignore_errors=True)
    with session_scope() as db:
        eps = [(f"{e.index:04d}", e.key, e.success) for e in db.query(EvaluationEpisode).filter_by(job_id=job_id)]
    local = []
    for name, key, success in eps:
        folder = root / "records" / name
        folder.mkdir(parents=True)
        for f in RECORD_FILES:
            if store.exists(f"{key}/{f}"):
                (folder / f).write_bytes(store.read_bytes(f"{key}/{f}"))
        local.append((name, folder, success))
    try:
        out = export_evaluations(local, task, root / "lerobot", fps)
        if out is not None:
            buf = io.BytesIO()
            with tarfile.open(fileobj=buf, mode="w") as tar:
                tar.add(out, arcname=f"evaluation-job{job_id}")
            store.put(f"evaluations/job{job_id}/lerobot.tar", buf.getvalue())
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _episodes_done(job_id: int) -> set[int]:
    with session_scope() as db:
        return {e.index for e in db.query(EvaluationEpisode).filter_by(job_id=job_id)}
