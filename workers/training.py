"""The ``train_policy`` job: a dataset snapshot → a versioned policy in the registry.

``policy.train`` does the training (plain functions); this module fetches the snapshot, reports
progress (step, loss, ETA) and the live loss curves, lets a cancel stop it, and makes a killed run
continue: the run's folder (``<work>/policy-training/job<id>``) keeps its checkpoints, and each new
checkpoint is also copied to the blob store, so a redelivered job — on this machine or another —
resumes from the last one instead of from zero. At the end the policy is scored offline on the
snapshot's held-out split and stored under ``policies/v<version>/`` with a ``Policy`` row.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import tarfile
import time
from pathlib import Path

import numpy as np
import sqlalchemy.exc
from sqlalchemy import func, select

from core.jsonable import finite
from core.training import TRAIN_FIELDS, TrainingParamsError, check_train_params
from server.db import session_scope
from server.models import Dataset, DatasetStatus, Policy
from server.settings import get_settings
from server.storage import BlobNotFound, get_blob_store
from workers.datasets.job import fetch_snapshot
from workers.jobs import JobCancelled

STATE_DIR, LATEST = "training", "latest.json"  # policy.resume's layout of a run's folder


def policy_prefix(version: int) -> str:
    return f"policies/v{version}"


def run(params: dict, reporter) -> dict:
    from policy.metrics import evaluate
    from policy.runtime import load_policy
    from policy.snapshot import load_snapshot
    from policy.train import EMA_DIR, TrainingCancelled, train

    settings = get_settings()
    store = get_blob_store(settings.storage_dir)
    params = check_train_params(params)
    with session_scope() as db:
        ds = db.get(Dataset, params["dataset_id"])
        if ds is None or ds.status != DatasetStatus.ready:
            raise TrainingParamsError(f"dataset {params['dataset_id']} is not ready to train on")
        version, content_hash, dataset_id, task = ds.version, ds.content_hash, ds.id, ds.task.value
    reporter.progress(0.0, f"fetching dataset v{version}")
    folder = fetch_snapshot(store, version, content_hash, settings.work_dir / "snapshots")
    snap = load_snapshot(folder)
    out = settings.work_dir / "policy-training" / f"job{reporter.job_id}"
    state_key = f"jobs/{reporter.job_id}/training-state"
    _restore_state(store, state_key, out)
    config = {k: params[k] for k in TRAIN_FIELDS if k in params}
    synced = [_latest(out)]
    last_curve = [0.0]
    curves: dict[str, list] = _resumed_curves(out)

    def progress(p) -> None:
        left = int(max(0.0, p.eta_s))
        eta = f"{left // 3600}:{left // 60 % 60:02d}:{left % 60:02d}"  # hours may pass 24
        reporter.progress(
            0.02 + 0.88 * p.step / max(1, p.steps), f"step {p.step}/{p.steps} loss {p.loss:.4f} ETA {eta}"
        )  # raises JobCancelled
        now = time.monotonic()
        if (latest := _latest(out)) != synced[0]:
            _save_state(store, state_key, out)
            synced[0] = latest
        curves["train"].append([p.step, round(p.loss, 6)])
        if p.val_loss is not None:
            curves["val"].append([p.step, round(p.val_loss, 6)])
        if now - last_curve[0] > 5 or p.step == p.steps:
            last_curve[0] = now
            _publish_curves(store, reporter.job_id, curves)

    try:
        train(config, snap, out, progress=progress, resume=True)
    except TrainingCancelled as e:
        raise JobCancelled(str(e)) from e
    if (out / "curves.json").exists():  # the whole run's curves, resumed parts included
        _publish_curves(store, reporter.job_id, json.loads((out / "curves.json").read_text()))
    reporter.progress(0.92, "evaluating offline")
    deployed = out / EMA_DIR if config.get("ema") else out  # with ema, the policy is the weights' average
    policy = load_policy(deployed, task=task)
    split = snap.evaluation_split()
    metrics = {"split": split, **evaluate(policy, snap, split=split, bootstrap=200)}
    if split != "train":
        metrics["train"] = {
            k: v
            for k, v in evaluate(policy, snap, split="train", bootstrap=50).items()
            if k in ("bc_mse", "episodes", "steps")
        }
    if deployed != out:  # the last step's weights, for comparison
        last = evaluate(load_policy(out, task=task), snap, split=split, bootstrap=50)
        metrics["last_step_weights"] = {"bc_mse": last["bc_mse"]}
    _write_heldout_predictions(deployed, policy, snap.select(split)[0], dataset_id)
    version_out = _register(store, deployed, params, metrics, dataset_id, task, reporter.job_id)
    reporter.log(
        f"policy v{version_out}: BC-MSE {metrics['bc_mse']['value']:.4f} on {split} "
        f"(random {metrics['random']['bc_mse']['value']:.4f})"
    )
    shutil.rmtree(out, ignore_errors=True)
    store_delete_prefix(store, f"jobs/{reporter.job_id}/training-state")
    return {"version": version_out, "metrics": metrics}


def _write_heldout_predictions(out: Path, policy, episode, dataset_id: int) -> None:
    """Predicted and recorded actions over one held-out episode, for the policies page to draw."""
    from policy.metrics import predict_episode

    predicted = predict_episode(policy, episode)
    recorded = episode.actions()
    (out / "heldout_predictions.json").write_text(
        json.dumps(
            {
                "dataset_id": dataset_id,
                "episode": episode.id,
                "frames": [f"/api/datasets/{dataset_id}/frames/{episode.id}/{t:06d}.jpg" for t in range(len(recorded))],
                "predicted": np.round(predicted, 5).tolist(),
                "recorded": np.round(recorded, 5).tolist(),
            }
        )
    )


def _latest(out: Path) -> str:
    p = out / STATE_DIR / LATEST
    return p.read_text() if p.exists() else ""


def _resumed_curves(out: Path) -> dict[str, list]:
    """The curves of the steps a resumed run already did (from its checkpoint), else empty ones."""
    if (out / STATE_DIR / LATEST).exists():
        folder = out / STATE_DIR / json.loads((out / STATE_DIR / LATEST).read_text())["folder"]
        if (folder / "state.json").exists():
            return json.loads((folder / "state.json").read_text())["curves"]
    return {"train": [], "val": []}


def _save_state(store, key: str, out: Path) -> None:
    """The newest checkpoint of the run (``policy.resume``'s folder), copied to the store for a
    redelivery elsewhere; ``latest.json`` last, so a half-copied checkpoint is never pointed at."""
    root = out / STATE_DIR
    latest = (root / LATEST).read_bytes()
    folder = root / json.loads(latest)["folder"]
    old = [k for k in store.list(key) if not k.endswith(LATEST)]
    for p in sorted(folder.glob("*")):
        store.put(f"{key}/{p.relative_to(out).as_posix()}", p.read_bytes())
    store.put(f"{key}/{STATE_DIR}/{LATEST}", latest)
    for k in old:  # the previous checkpoint
        if f"/{folder.name}/" not in k:
            store.delete(k)


def _restore_state(store, key: str, out: Path) -> None:
    """A checkpoint left in the store by an earlier delivery of this job, when this machine has none."""
    if (out / STATE_DIR / LATEST).exists():
        return
    keys = list(store.list(key))
    if not keys:
        return
    for k in keys:
        target = out / k[len(key) + 1 :]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(store.read_bytes(k))


def store_delete_prefix(store, prefix: str) -> None:
    for k in list(store.list(prefix)):
        try:
            store.delete(k)
        except BlobNotFound:
            pass


def curves_key(job_id: int) -> str:
    return f"jobs/{job_id}/curves.json"


def _publish_curves(store, job_id: int, curves: dict) -> None:
    """The loss curves so far, where the policies page reads them while the job runs."""
    store.put(curves_key(job_id), json.dumps(curves).encode())


def checkpoint_archive(out: Path, files: list[Path], name: str) -> bytes:
    """The checkpoint folder as one tar (what a robot controller downloads and checks by sha256);
    entries in a fixed order with fixed times, so the same checkpoint gives the same bytes."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in files:
            info = tar.gettarinfo(p, arcname=f"{name}/{p.relative_to(out).as_posix()}")
            info.mtime, info.uid, info.gid, info.uname, info.gname = 0, 0, 0, "", ""
            with open(p, "rb") as f:
                tar.addfile(info, f)
    return buf.getvalue()


def _register(store, out: Path, params: dict, metrics: dict, dataset_id: int, task: str, job_id: int) -> int:
    """Store the checkpoint folder under the next free version and record it (jobs may race: retry)."""
    from policy.checkpoint import read_config

    files = sorted(p for p in out.rglob("*") if p.is_file() and STATE_DIR not in p.relative_to(out).parts)
    config = read_config(out)
    for _ in range(10):
        with session_scope() as db:
            version = (db.scalar(select(func.max(Policy.version))) or 0) + 1
        prefix = policy_prefix(version)
        for p in files:
            store.put(f"{prefix}/{p.relative_to(out).as_posix()}", p.read_bytes())
        archive = checkpoint_archive(out, files, f"policy-v{version}")
        store.put(f"{prefix}.tar", archive)
        try:
            with session_scope() as db:
                db.add(
                    Policy(
                        version=version,
                        task=task,
                        model=params["model"],
                        dataset_id=dataset_id,
                        key=prefix,
                        archive_sha256=hashlib.sha256(archive).hexdigest(),
                        config=config,
                        metrics=finite(metrics),
                        job_id=job_id,
                    )
                )
            return version
        except sqlalchemy.exc.IntegrityError:
            continue
    raise RuntimeError("could not claim a policy version after 10 tries")
