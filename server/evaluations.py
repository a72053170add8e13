"""Deployments and their closed-loop episodes: a deploy_policy job's parameters and the checks
before it runs (the API refuses at once; the job checks again when it starts), and a job's success
rate with its Wilson 95 % interval, counted from the episodes an operator or the simulator judged.
Shared by the API (an operator's mark changes the rate) and the deployment job."""

from __future__ import annotations

from sqlalchemy.orm import Session

from core.evaluation import wilson_interval
from server.models import EvaluationEpisode, ModelStatus, Policy, Robot

DEFAULTS = {
    "episodes": 10,
    "split": "heldout",
    "max_steps": 300,
    "mode": "stepwise",
    "rate_hz": 10.0,
    "step_length_m": None,
    "seed_offset": 0,
    "registry_url": None,
}  # where the robot fetches the policy; None: DEMOAT_PUBLIC_BASE_URL


def evaluation_summary(db: Session, job_id: int) -> dict:
    eps = db.query(EvaluationEpisode).filter_by(job_id=job_id).order_by(EvaluationEpisode.index).all()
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
    }


class DeploymentError(ValueError):
    """The deployment cannot run as asked; the message says what to change."""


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
        if not isinstance(out.get(k), int) or isinstance(out.get(k), bool):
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
    url = out["registry_url"]
    if url is not None and not (isinstance(url, str) and url.startswith(("http://", "https://")) and len(url) < 500):
        raise DeploymentError("registry_url must be the http(s) address at which the robot reaches this server")
    return out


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
