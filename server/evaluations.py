"""Deployments and their closed-loop episodes: a deploy_policy job's parameters and the checks
before it runs (the API refuses at once; the job checks again when it starts), and a job's success
rate with its Wilson 95 % interval, counted from the episodes an operator or the simulator judged.
Shared by the API (an operator's mark changes the rate) and the deployment job. An episode's
record read back as the 3D view's timeline (``episode_timeline``, for server/viewer.py)."""

from __future__ import annotations

import io
import json

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.action import MAX_ENSEMBLE_MEMBERS, TEST_CROPS
from core.evaluation import MILESTONE, failure_mode, wilson_interval
from server.models import EvaluationEpisode, Job, JobKind, ModelStatus, Policy, Robot
from server.storage import BlobNotFound
from server.timeline import Timeline

DEFAULTS = {
    "episodes": 10,
    "split": "heldout",
    "max_steps": 300,
    "mode": "stepwise",
    "rate_hz": 10.0,
    "step_length_m": None,
    "min_step_norm": None,  # lengthen shorter predicted translations to it (robot.control.EpisodeSpec)
    "seed_offset": 0,
    "registry_url": None,
    "ensemble_with": [],  # other policy versions acting with it as one (policy.ensemble: the mean action)
    "test_crops": 1,  # the robot acts on the mean action of this many crops of each frame (policy.runtime)
}  # where the robot fetches the policy; None: DEMOAT_PUBLIC_BASE_URL


def evaluation_summary(db: Session, job_id: int) -> dict:
    eps = db.query(EvaluationEpisode).filter_by(job_id=job_id).order_by(EvaluationEpisode.index).all()
    return summarise_episodes(eps)


def summarise_episodes(eps: list[EvaluationEpisode]) -> dict:
    """Episodes counted: outcomes, the success rate over the judged ones with its Wilson 95 %
    interval, and the partial success where the simulator judged it."""
    outcomes: dict[str, int] = {}
    for e in eps:
        outcomes[e.outcome] = outcomes.get(e.outcome, 0) + 1
    judged = [e for e in eps if e.success is not None]
    wins = sum(1 for e in judged if e.success)
    lo, hi = wilson_interval(wins, len(judged))
    return {
        "episodes": len(eps),
        "judged": len(judged),
        "successes": wins,
        "success_rate": wins / len(judged) if judged else 0.0,
        "ci95": [lo, hi],
        "outcomes": outcomes,
        "milestone": milestone_summary(eps),
    }


def milestone_summary(eps: list[EvaluationEpisode]) -> dict | None:
    """The paper's partial success over the episodes the simulator judged it for (push: reached
    the object; stack: grasped it; ``core.evaluation.MILESTONE``), with its Wilson 95 % interval;
    None where no episode has it (a real robot's)."""
    if not eps:
        return None
    name = MILESTONE[eps[0].task.value]
    seen = [m[name] for e in eps if isinstance(m := (e.summary or {}).get("milestones"), dict) and name in m]
    if not seen:
        return None
    k = sum(bool(v) for v in seen)
    lo, hi = wilson_interval(k, len(seen))
    return {"name": name, "count": k, "judged": len(seen), "rate": k / len(seen), "ci95": [lo, hi]}


def results_table(db: Session, task: str | None = None) -> list[dict]:
    """The paper's table from what was deployed: one row per deployment job that ran an episode,
    its policy (model, augmentations, data fraction, offline BC-MSE against random actions) beside
    its closed-loop partial and full success with Wilson 95 % intervals. Four queries, whatever the
    number of rows."""
    jobs = db.scalars(select(Job).where(Job.kind == JobKind.deploy_policy).order_by(Job.id)).all()
    by_job: dict[int, list[EvaluationEpisode]] = {}
    if jobs:
        q = select(EvaluationEpisode).where(EvaluationEpisode.job_id.in_([j.id for j in jobs]))
        for e in db.scalars(q.order_by(EvaluationEpisode.index)):
            by_job.setdefault(e.job_id, []).append(e)
    jobs = [j for j in jobs if j.id in by_job]
    if not jobs:
        return []
    versions = {j.params.get("policy_version") for j in jobs}
    policies = {p.version: p for p in db.scalars(select(Policy).where(Policy.version.in_(versions)))}
    robot_ids = {j.params.get("robot_id") for j in jobs}
    robots = {r.id: r for r in db.scalars(select(Robot).where(Robot.id.in_(robot_ids)))}
    rows = []
    for job in jobs:
        eps = by_job[job.id]
        if task is not None and eps[0].task.value != task:
            continue
        policy, robot = policies.get(job.params.get("policy_version")), robots.get(job.params.get("robot_id"))
        rows.append(
            {
                "job_id": job.id,
                "status": job.status.value,
                "created_at": job.created_at.isoformat(),
                "task": eps[0].task.value,
                "split": job.params.get("split", DEFAULTS["split"]),
                "policy": _policy_row(policy, job.params.get("policy_version")),
                "ensemble_with": job.params.get("ensemble_with") or [],
                "test_crops": job.params.get("test_crops", DEFAULTS["test_crops"]),
                "robot": {"id": robot.id, "name": robot.name, "driver": robot.driver} if robot else None,
                **summarise_episodes(eps),
                "failure_modes": failure_modes(eps, deployed_max_steps(job)),
            }
        )
    return rows


def failure_modes(eps: list[EvaluationEpisode], max_steps: int) -> dict[str, int]:
    """How many episodes ended each way (``core.evaluation.failure_mode``: success, a failure mode
    the simulator's milestones tell, or unjudged), most common first."""
    counts: dict[str, int] = {}
    for e in eps:
        mode = episode_failure_mode(e, max_steps)
        counts[mode] = counts.get(mode, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def episode_failure_mode(e: EvaluationEpisode, max_steps: int) -> str:
    """How one episode ended (``core.evaluation.failure_mode`` on its summary's milestones)."""
    return failure_mode(e.task.value, e.success, (e.summary or {}).get("milestones"), max_steps)


def deployed_max_steps(job: Job) -> int:
    """The control steps a deployment job gave each episode."""
    return int((job.params or {}).get("max_steps") or DEFAULTS["max_steps"])


def _policy_row(policy: Policy | None, version: int | None) -> dict:
    """What the results table shows of a policy: its recipe and its offline error."""
    if policy is None:
        return {"version": version, "deleted": True}
    m, cfg = policy.metrics or {}, policy.config or {}  # the checkpoint's config.json (policy.train)
    training = cfg.get("training") or {}
    bc = (m.get("bc_mse") or {}).get("value")
    rand = ((m.get("random") or {}).get("bc_mse") or {}).get("value")
    return {
        "version": policy.version,
        "status": policy.status.value,
        "model": policy.model,
        "dataset_id": policy.dataset_id,
        "augmentations": list(cfg.get("augmentations") or []),
        "fraction": training.get("fraction", 1.0),
        "steps": training.get("steps"),
        "chunk": (training.get("config") or {}).get("chunk", 1),
        "offline_split": m.get("split"),
        "bc_mse": bc,
        "bc_mse_ci95": (m.get("bc_mse") or {}).get("ci95"),
        "random_bc_mse": rand,
        "random_ratio": rand / bc if bc and rand else None,
    }


class DeploymentError(ValueError):
    """The deployment cannot run as asked; the message says what to change."""


def _row_id(v) -> bool:
    """A whole number a database key can hold (1 … 2³¹ − 1)."""
    return isinstance(v, int) and not isinstance(v, bool) and 1 <= v < 2**31


def check_deploy_params(params: dict) -> dict:
    """Known fields and sane values (the API's check; the robot's state is checked when it runs)."""
    unknown = set(params) - {"policy_version", "robot_id", *DEFAULTS}
    if unknown:
        raise DeploymentError(
            f"unknown deploy_policy params: {', '.join(sorted(unknown))}; known: policy_version, "
            f"robot_id, {', '.join(DEFAULTS)}"
        )
    out = {**DEFAULTS, **params}
    for k in ("policy_version", "robot_id"):
        if not _row_id(out.get(k)):
            raise DeploymentError(f"deploy_policy needs {k}")
    if not isinstance(out["episodes"], int) or not 1 <= out["episodes"] <= 1000:
        raise DeploymentError("episodes must be a whole number from 1 to 1000")
    if out["split"] not in ("heldout", "train"):
        raise DeploymentError("split must be heldout (held-out rooms and objects) or train")
    if out["mode"] not in ("stepwise", "streaming"):
        raise DeploymentError("mode must be stepwise or streaming")
    if not isinstance(out["max_steps"], int) or not 1 <= out["max_steps"] <= 10_000:
        raise DeploymentError("max_steps must be a whole number from 1 to 10000")
    if not isinstance(out["rate_hz"], int | float) or not 0.5 <= out["rate_hz"] <= 100:
        raise DeploymentError("rate_hz must be from 0.5 to 100")
    if out["step_length_m"] is not None and not (
        isinstance(out["step_length_m"], int | float) and 0 < out["step_length_m"] <= 0.2
    ):
        raise DeploymentError("step_length_m must be above 0 and at most 0.2 m (the controller caps it further)")
    least = out["min_step_norm"]
    if least is not None and not (isinstance(least, int | float) and not isinstance(least, bool) and 0 <= least <= 1):
        raise DeploymentError("min_step_norm must be from 0 to 1 (normalised units), or null to act as predicted")
    others = [] if out["ensemble_with"] is None else out["ensemble_with"]
    if not isinstance(others, list) or not all(_row_id(v) for v in others):
        raise DeploymentError("ensemble_with must be a list of policy versions")
    out["ensemble_with"] = list(others)  # the job's own list, never DEFAULTS' one
    if len(set(others)) != len(others) or out["policy_version"] in others:
        raise DeploymentError("ensemble_with must name other policy versions, each once")
    if len(others) > MAX_ENSEMBLE_MEMBERS - 1:
        raise DeploymentError(
            f"an ensemble has at most {MAX_ENSEMBLE_MEMBERS} policies (the robot runs each every step)"
        )
    if out["test_crops"] not in TEST_CROPS or isinstance(out["test_crops"], bool):
        raise DeploymentError(
            f"test_crops must be one of {', '.join(map(str, TEST_CROPS))} (1: the centre crop, as trained; "
            "5: the centre and the corners; 9: a 3×3 grid)"
        )
    url = out["registry_url"]
    if url is not None and not (isinstance(url, str) and url.startswith(("http://", "https://")) and len(url) < 500):
        raise DeploymentError("registry_url must be the http(s) address at which the robot reaches this server")
    return out


def ensemble_members(db: Session, versions: list[int]) -> list[Policy | None]:
    """The policies ``ensemble_with`` names, in its order (None where a version does not exist)."""
    if not versions:
        return []
    found = {p.version: p for p in db.scalars(select(Policy).where(Policy.version.in_(versions)))}
    return [found.get(v) for v in versions]


def check_ensemble(policy: Policy, members: list[Policy | None], versions: list[int]) -> None:
    """Why the policies of ``ensemble_with`` cannot act with ``policy`` as one; nothing when they can.
    They must exist, be usable, and come from the same dataset (their translations' normalisation)."""
    for version, member in zip(versions, members, strict=True):
        if member is None:
            raise DeploymentError(f"no policy version {version} to ensemble with")
        if member.status == ModelStatus.rejected:
            raise DeploymentError(f"policy v{version} was rejected; it cannot join an ensemble")
        if member.task != policy.task:
            raise DeploymentError(f"policy v{version} does {member.task.value}, v{policy.version} {policy.task.value}")
        if member.dataset_id is None or policy.dataset_id is None:
            raise DeploymentError(
                f"the dataset of v{version if member.dataset_id is None else policy.version} was deleted: "
                "an ensemble's members must be known to share one dataset"
            )
        if member.dataset_id != policy.dataset_id:
            raise DeploymentError(
                f"policy v{version} was trained on another dataset than v{policy.version}: an ensemble's "
                "members share one dataset (their actions' normalisation)"
            )


def preflight(policy: Policy | None, robot: Robot | None, status: dict) -> None:
    """Why this policy cannot run on this robot now, as a DeploymentError; nothing when it can."""
    if policy is None:
        raise DeploymentError("no such policy version")
    if policy.status == ModelStatus.rejected:
        raise DeploymentError(f"policy v{policy.version} was rejected; deploy an accepted or trained one")
    if robot is None:
        raise DeploymentError("no such robot")
    task = status.get("task")
    if task and task != policy.task.value:
        raise DeploymentError(
            f"robot {robot.name} is set up for {task}, but policy v{policy.version} does {policy.task.value}"
        )
    if status.get("fault"):
        raise DeploymentError(f"robot {robot.name} is faulted ({status['fault']}): clear it on the robot first")
    if status.get("estopped"):
        raise DeploymentError(f"robot {robot.name} is e-stopped: release it (reset) and arm it first")
    if not status.get("armed"):
        raise DeploymentError(f"robot {robot.name} is disarmed: an operator must arm it first")
    if status.get("busy"):
        raise DeploymentError(f"robot {robot.name} is running another episode")


class EpisodeRecordMissing(LookupError):
    """The episode has no recorded steps in the store (a failed start, or not copied yet)."""


MAX_FRUSTUMS = 300  # a longer episode shows every k-th step (and every flagged one), its path through them


def episode_timeline(store, key: str, thumb_px: int) -> tuple[Timeline, dict[str, np.ndarray]]:
    """An evaluation episode's record (``robot/recording.py``'s folder under ``key``) as the 3D
    view's timeline: one frame per control step with the measured camera-to-world pose, flagged
    where the safety layer clipped the action or the step was refused or dropped; and each step's
    camera frame from the video as a ``thumb_px`` square thumbnail (RGB), by frame name."""
    try:
        lines = store.read_bytes(f"{key}/steps.jsonl").decode().splitlines()
    except BlobNotFound:
        raise EpisodeRecordMissing("this episode has no recorded steps to show") from None
    # the k-th line is step k, whose picture is the video's k-th frame
    steps = [(k, s) for k, s in enumerate(json.loads(line) for line in lines if line.strip())]
    steps = [(k, s) for k, s in steps if isinstance(s.get("pose"), dict)]
    if not steps:
        raise EpisodeRecordMissing("this episode has no recorded steps to show")
    stride, last = max(1, -(-len(steps) // MAX_FRUSTUMS)), steps[-1][0]
    frames, flagged = [], {}
    for k, s in steps:
        why = [w for w in ("clipped", "refused", "dropped") if s.get(w)]
        for w in why:
            flagged.setdefault(w, []).append(k)
        frames.append(
            {
                "i": k,
                "name": f"{k:05d}",
                "stamp": s.get("t", 0.0),
                "registered": k % stride == 0 or k == last or bool(why),
                "R": s["pose"]["R"],
                "c": s["pose"]["c"],
                "flags": why,
            }
        )
    thumbs, size = _video_thumbnails(store, f"{key}/video.mp4", {f["i"] for f in frames if f["registered"]}, thumb_px)
    flags = [{"flag": w, "frames": ks} for w, ks in flagged.items()]
    return Timeline(frames=frames, flags=flags, camera={}, scale=None, size=size), thumbs


def _video_thumbnails(store, key: str, wanted: set[int], px: int) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """Frame k of the episode's video is the picture the policy saw at step k."""
    import av
    import cv2

    try:
        data = store.read_bytes(key)
    except BlobNotFound:
        return {}, (4, 3)  # recorded without video: frustums without pictures, of a usual camera's shape
    out, size = {}, (4, 3)
    with av.open(io.BytesIO(data)) as container:
        for k, frame in enumerate(container.decode(video=0)):
            size = (frame.width, frame.height)
            if k in wanted:
                img = frame.to_ndarray(format="rgb24")
                out[f"{k:05d}"] = cv2.resize(img, (px, px), interpolation=cv2.INTER_AREA)
            if k >= max(wanted, default=-1):
                break
    return out, size
