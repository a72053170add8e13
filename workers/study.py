"""The ``policy_study`` job: a grid of training runs on one dataset — augmentations (none, each
alone, every pair: the paper's heatmap) × data fractions × seeds — each scored offline on the
held-out split. Each finished run's result is stored at once (``studies/job<id>/<run>.json``), so a
redelivered or re-run study skips what is done; a run in progress resumes from its checkpoint.
The result holds the BC-MSE heatmap over augmentation pairs and the data-fraction curve.
"""

from __future__ import annotations

import json
import shutil

import numpy as np

from core.jsonable import finite
from core.training import AUGMENTATIONS, TrainingParamsError, check_study_params, study_cells
from server.db import session_scope
from server.models import Dataset, DatasetStatus
from server.settings import get_settings
from server.storage import BlobNotFound, get_blob_store
from workers.datasets.job import fetch_snapshot
from workers.jobs import JobCancelled


def cell_key(job_id: int, name: str) -> str:
    return f"studies/job{job_id}/{name}.json"


def run(params: dict, reporter) -> dict:
    from policy.metrics import evaluate
    from policy.runtime import load_policy
    from policy.snapshot import SnapshotError, load_snapshot
    from policy.train import TrainingCancelled, train

    params = check_study_params(params)
    settings = get_settings()
    store = get_blob_store(settings.storage_dir)
    with session_scope() as db:
        ds = db.get(Dataset, params["dataset_id"])
        if ds is None or ds.status != DatasetStatus.ready:
            raise TrainingParamsError(f"dataset {params['dataset_id']} is not ready to train on")
        version, content_hash = ds.version, ds.content_hash
    snap = load_snapshot(fetch_snapshot(store, version, content_hash, settings.work_dir / "snapshots"))
    split = snap.evaluation_split()
    cells = study_cells(params)
    results = []
    for k, cell in enumerate(cells):
        try:
            results.append(json.loads(store.read_bytes(cell_key(reporter.job_id, cell["name"]))))
            continue  # done by an earlier delivery
        except BlobNotFound:
            pass
        out = settings.work_dir / "studies" / f"job{reporter.job_id}" / cell["name"].replace("#", "_s")
        config = {
            "model": params["model"],
            "augmentations": cell["augmentations"],
            "fraction": cell["fraction"],
            "seed": cell["seed"],
            "steps": params["steps"],
            "batch_size": params.get("batch_size", 16),
            "lr": params.get("lr", 1e-4),
            "label_source": params.get("label_source", "pipeline"),
            "checkpoint_every": max(50, params["steps"] // 4),
        }

        def progress(p, k=k, cell=cell) -> None:
            reporter.progress(
                (k + p.step / max(1, p.steps)) / len(cells),
                f"run {k + 1}/{len(cells)} {cell['name']}: step {p.step}/{p.steps}",
            )

        try:
            train(config, snap, out, progress=progress, resume=True)
        except TrainingCancelled as e:
            raise JobCancelled(str(e)) from e
        except SnapshotError as e:  # e.g. a data fraction too small for this dataset: the rest goes on
            result = {**cell, "skipped": str(e)}
            store.put(cell_key(reporter.job_id, cell["name"]), json.dumps(result).encode())
            results.append(result)
            reporter.log(f"run {cell['name']} skipped: {e}", level="warning")
            continue
        report = evaluate(load_policy(out), snap, split=split, bootstrap=200)
        result = finite(
            {
                **cell,
                "split": split,
                "bc_mse": report["bc_mse"],
                "random_bc_mse": report["random"]["bc_mse"],
                "direction_error_deg": report.get("direction_error_deg"),
                "gripper_accuracy": report.get("gripper_accuracy"),
            }
        )
        store.put(cell_key(reporter.job_id, cell["name"]), json.dumps(result).encode())
        results.append(result)
        shutil.rmtree(out, ignore_errors=True)
    summary = summarise(results)
    reporter.log(f"study of {len(results)} runs on dataset v{version}")
    return finite({"runs": len(results), "split": split, **summary})


def summarise(results: list[dict]) -> dict:
    """The heatmap (mean BC-MSE over seeds and fractions for each pair of augmentations, the diagonal
    for one alone, ``none`` for none) and the data-fraction curve (mean BC-MSE per fraction and
    augmentation set)."""
    skipped = [r["name"] for r in results if "skipped" in r]
    results = [r for r in results if "skipped" not in r]
    names = list(AUGMENTATIONS)
    heat = [[None] * len(names) for _ in names]
    none = [r["bc_mse"]["value"] for r in results if not r["augmentations"]]
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            want = {a, b}
            vals = [r["bc_mse"]["value"] for r in results if set(r["augmentations"]) == want]
            heat[i][j] = float(np.mean(vals)) if vals else None
    curve: dict[str, dict[str, float]] = {}
    for r in results:
        key = "+".join(r["augmentations"]) or "none"
        curve.setdefault(key, {}).setdefault(f"{r['fraction']:g}", []).append(r["bc_mse"]["value"])
    curve = {
        k: {f: float(np.mean(v)) for f, v in sorted(fr.items(), key=lambda x: float(x[0]))} for k, fr in curve.items()
    }
    return {
        "augmentations": names,
        "heatmap_bc_mse": heat,
        "none_bc_mse": float(np.mean(none)) if none else None,
        "fraction_curve_bc_mse": curve,
        "results": results,
        "skipped": skipped,
    }
