"""The ``build_dataset`` job: accepted demos in the database → an immutable snapshot in the store.

The API records the ``Dataset`` row (its version, selection and split protocol) and launches this
job with its id. The job fetches each selected demo's small frames and actions from the blob store,
turns them into episodes (one per trajectory segment), assigns the splits, writes the snapshot
(``policy.snapshot``'s folder format, with a content hash), and uploads it under
``datasets/v<version>/`` with a tar of the whole folder for download. A redelivered job builds the
same snapshot again (the inputs are frozen by the selection and the demos' stored outputs).
"""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from collections import Counter
from pathlib import Path

from core.staging import publish, staging_folder
from policy.snapshot import assign_splits, load_snapshot, write_snapshot
from server.db import session_scope
from server.demo_selection import Selection, SplitProtocol, accepted_demos
from server.models import Dataset, DatasetStatus
from server.settings import get_settings
from server.storage import BlobNotFound, derived_key, get_blob_store
from workers.datasets.episodes import EpisodeError, from_workspace


class DatasetBuildError(ValueError):
    """The selection cannot make a dataset; the message says what to change."""


def dataset_prefix(version: int) -> str:
    return f"datasets/v{version}"


def run(params: dict, reporter) -> dict:
    dataset_id = int(params["dataset_id"])
    settings = get_settings()
    store = get_blob_store(settings.storage_dir)
    work = settings.work_dir / "datasets" / f"d{dataset_id}"
    shutil.rmtree(work, ignore_errors=True)
    try:
        with session_scope() as db:
            ds = db.get(Dataset, dataset_id)
            if ds is None:
                raise DatasetBuildError(f"no dataset {dataset_id}")
            version, name = ds.version, ds.name
            sel, protocol = Selection.parse(ds.selection), SplitProtocol.parse(ds.splits)
            demos = [(d.id, d.scene, list(d.objects or []), d.scale) for d in accepted_demos(db, sel)]
        if not demos:
            raise DatasetBuildError("no accepted demo matches the selection: accept demos in review, or widen it")
        episodes = []
        for k, (demo_id, scene, objects, _scale) in enumerate(demos):
            ws = _fetch_demo(store, demo_id, work / "demos" / str(demo_id))
            try:
                episodes += from_workspace(
                    ws,
                    episode_id=f"d{demo_id}",
                    scene=scene,
                    objects=objects,
                    demo_id=demo_id,
                    missing_gripper=protocol.missing_gripper,
                    labels=_provenance(ws),
                )
            except EpisodeError as e:
                raise DatasetBuildError(str(e)) from e
            reporter.progress(0.7 * (k + 1) / len(demos), f"demo {k + 1}/{len(demos)}")
        assign_splits(
            episodes,
            protocol.test_scenes,
            protocol.test_objects,
            protocol.test_fraction,
            protocol.val_fraction,
            protocol.seed,
        )
        splits = Counter(ep.split for ep in episodes)
        if (protocol.test_scenes or protocol.test_objects or protocol.test_fraction) and not splits["test"]:
            raise DatasetBuildError(
                "the split protocol holds out nothing: no selected demo is in the held-out "
                "scenes or objects; name ones that the selection contains"
            )
        if not splits["train"]:
            raise DatasetBuildError("the split protocol leaves nothing to train on: hold out fewer scenes or objects")
        folder = work / "snapshot"
        manifest = write_snapshot(
            folder,
            episodes,
            {
                "task": sel.task,
                "id": f"{sel.task}-v{version}",
                "seed": protocol.seed,
                "name": name,
                "selection": sel.to_json(),
                "split_protocol": protocol.to_json(),
            },
        )
        reporter.progress(0.8, "uploading the snapshot")
        size = _upload(store, folder, dataset_prefix(version))
        counts = snapshot_counts(folder)
        with session_scope() as db:
            ds = db.get(Dataset, dataset_id)
            ds.status, ds.content_hash, ds.key = DatasetStatus.ready, manifest["hash"], dataset_prefix(version)
            ds.size_bytes, ds.counts, ds.error = size, counts, None
        reporter.log(
            f"dataset v{version}: {counts['episodes']} episodes, {counts['steps']} steps, hash {manifest['hash'][:12]}"
        )
        return {"dataset_id": dataset_id, "version": version, "hash": manifest["hash"], **counts}
    except Exception as e:
        with session_scope() as db:
            ds = db.get(Dataset, dataset_id)
            if ds is not None:
                ds.status, ds.error = DatasetStatus.failed, str(e)
        raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _fetch_demo(store, demo_id: int, ws: Path) -> Path:
    """The demo's small frames, frames.json and actions.csv (and the labels' provenance)."""
    ws.mkdir(parents=True, exist_ok=True)
    for name in ("frames.json", "actions.csv", "reconstruction.json", "gripper.json"):
        try:
            (ws / name).write_bytes(store.read_bytes(derived_key(demo_id, name)))
        except BlobNotFound:
            if name in ("frames.json", "actions.csv"):
                raise DatasetBuildError(f"demo {demo_id} has no {name}: its pipeline did not finish") from None
    (ws / "frames" / "small").mkdir(parents=True, exist_ok=True)
    for row in json.loads((ws / "frames.json").read_text())["frames"]:
        target = ws / "frames" / "small" / row["name"]
        target.write_bytes(store.read_bytes(derived_key(demo_id, "frames", "small", row["name"])))
    return ws


def _provenance(ws: Path) -> dict:
    """Where the episode's labels came from: the reconstruction's settings, the finger detector."""
    out = {}
    if (ws / "reconstruction.json").exists():
        rec = json.loads((ws / "reconstruction.json").read_text())
        out["reconstruction"] = {k: rec.get(k) for k in ("mapper", "upsample", "reprojection_px")}
    if (ws / "gripper.json").exists():
        out["finger_model"] = json.loads((ws / "gripper.json").read_text()).get("source")
    return out


def _upload(store, folder: Path, prefix: str) -> int:
    """Every file of the snapshot under ``prefix``, and ``prefix.tar`` for download; the bytes stored."""
    size = 0
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            rel = path.relative_to(folder).as_posix()
            data = path.read_bytes()
            store.put(f"{prefix}/{rel}", data)
            size += len(data)
            tar.add(path, arcname=f"{Path(prefix).name}/{rel}")
    store.put(f"{prefix}.tar", buf.getvalue())
    return size


def snapshot_counts(folder: Path) -> dict:
    """Episodes and steps per split, scene and object, for the datasets page."""
    snap = load_snapshot(folder)
    eps = snap.manifest["episodes"]
    by = {"split": Counter(), "scene": Counter(), "object": Counter()}
    steps = {"split": Counter(), "scene": Counter(), "object": Counter()}
    for e in eps:
        for key, values in (
            ("split", [e["split"]]),
            ("scene", [e["scene"] or "(none)"]),
            ("object", e["objects"] or ["(none)"]),
        ):
            for v in values:
                by[key][v] += 1
                steps[key][v] += e["steps"]
    return {
        "episodes": len(eps),
        "steps": sum(e["steps"] for e in eps),
        **{f"by_{k}": {v: {"episodes": by[k][v], "steps": steps[k][v]} for v in sorted(by[k])} for k in by},
    }


def fetch_snapshot(store, version: int, content_hash: str, cache: Path) -> Path:
    """A dataset's snapshot as a local folder (cached by version and verified by its hash)."""
    folder = cache / f"v{version}-{content_hash[:12]}"
    if (folder / "manifest.json").exists():
        return folder
    with staging_folder(folder) as tmp:
        with tarfile.open(fileobj=io.BytesIO(store.read_bytes(f"{dataset_prefix(version)}.tar"))) as tar:
            tar.extractall(tmp, filter="data")
        inner = tmp / f"v{version}"
        snap = load_snapshot(inner, verify=True)
        if snap.hash != content_hash:
            raise DatasetBuildError(f"dataset v{version} in storage has hash {snap.hash[:12]}, not {content_hash[:12]}")
        if not publish(inner, folder) and not (folder / "manifest.json").exists():
            raise DatasetBuildError(f"{folder} holds something that is not dataset v{version}: remove it")
    return folder  # this writer's copy, or an identical one another job cached meanwhile
