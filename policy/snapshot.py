"""Dataset snapshots: frozen, hashed folders of episodes that policies train and are evaluated on.

A snapshot is a folder::

    manifest.json                       format, id, content hash, task, action layout, episodes, splits
    episodes/<id>/frames/000000.jpg     240×240 RGB frames (the pipeline's small frames), frame t
    episodes/<id>/actions.npy           float32 (steps, 10): the action at frame t (core.action layout)
    episodes/<id>/actions_gt.npy        optional: the simulator's ground truth, same layout

An episode may name steps whose motion is not to be imitated (``unimitated``: a slip the
demonstrator went on to correct): their frames stay, and so does the correction that follows.

Splits belong to the snapshot: every episode names its split, and a seeded ``rank`` in [0, 1) nests
the training fractions (an episode is in fraction ``f`` iff ``rank < f``, so 10 % lies inside 50 %).

Example::

    >>> import numpy as np, tempfile
    >>> frames = np.zeros((3, 240, 240, 3), np.uint8)
    >>> actions = np.zeros((3, 10), np.float32); actions[:, 3] = actions[:, 7] = 1
    >>> eps = [EpisodeData(id=f"e{i}", frames=frames, actions=actions, split=s, scene="kitchen",
    ...                    objects=["box"]) for i, s in enumerate(["train", "test"])]
    >>> folder = tempfile.mkdtemp()
    >>> manifest = write_snapshot(folder, eps, {"task": "push"})
    >>> snap = load_snapshot(folder)
    >>> [e.id for e in snap.select("train")]
    ['e0']
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core.action import ACTION_DIM, ACTION_LAYOUT, TRANSLATION
from core.frames import SMALL
from core.staging import publish, staging_folder

FORMAT = "demoat-snapshot/1"
TASKS = ("push", "stack")
SPLITS = ("train", "val", "test")
LABEL_SOURCES = ("pipeline", "ground_truth")
JPEG_QUALITY = 95


class SnapshotError(ValueError):
    """A snapshot that cannot be written or read; the message says what to change."""


@dataclass
class EpisodeData:
    """One episode to write: frames (arrays ``(steps, 240, 240, 3)`` RGB uint8, or paths to
    240×240 JPEG files, copied byte for byte) and their actions ``(steps, 10)``."""

    id: str
    frames: np.ndarray | Sequence[np.ndarray] | Sequence[str | os.PathLike]
    actions: np.ndarray
    split: str
    scene: str = ""
    objects: list[str] = field(default_factory=list)
    demo_id: int | None = None
    scale: float = 1.0  # the trajectory scale the translations were divided by (trajectory units)
    metric_scale_m: float | None = None  # the same scale in metres, when known (metric dx = dx · this)
    labels: dict[str, Any] = field(default_factory=dict)  # provenance: reconstruction, finger model…
    actions_gt: np.ndarray | None = None
    # steps whose motion training must not imitate (a slip off course, corrected in the steps after it)
    unimitated: Sequence[int] = ()


@dataclass(frozen=True)
class Episode:
    """One episode of a loaded snapshot (frames are read on demand)."""

    id: str
    folder: Path
    demo_id: int | None
    scene: str
    objects: tuple[str, ...]
    split: str
    rank: float
    steps: int
    scale: float
    metric_scale_m: float | None
    labels: dict
    unimitated: tuple[int, ...] = ()

    def frame_path(self, t: int) -> Path:
        return self.folder / "frames" / f"{t:06d}.jpg"

    def frame(self, t: int) -> np.ndarray:
        """Frame ``t`` as RGB uint8 ``(240, 240, 3)``."""
        bgr = cv2.imread(str(self.frame_path(t)), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SnapshotError(f"cannot read {self.frame_path(t)}: re-create the snapshot")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def actions(self, ground_truth: bool = False) -> np.ndarray:
        """``(steps, 10)`` float32; ``ground_truth=True`` reads the simulator's labels."""
        path = self.folder / ("actions_gt.npy" if ground_truth else "actions.npy")
        if not path.exists():
            raise SnapshotError(f"episode {self.id} has no {path.name}: build the snapshot with ground truth")
        return np.load(path, allow_pickle=False)


@dataclass(frozen=True)
class Snapshot:
    """A loaded snapshot: its manifest and episodes; :meth:`select` picks a split and fraction."""

    folder: Path
    manifest: dict
    episodes: tuple[Episode, ...]

    @property
    def id(self) -> str:
        return self.manifest["id"]

    @property
    def hash(self) -> str:
        return self.manifest["hash"]

    @property
    def task(self) -> str:
        return self.manifest["task"]

    @property
    def normalisation(self) -> dict:
        return self.manifest["normalisation"]

    def counts(self) -> dict[str, int]:
        """Episodes per split (``{"train": 40, "val": 5, "test": 8}``); unlike :meth:`select`, never raises."""
        return {s: sum(e.split == s for e in self.episodes) for s in SPLITS}

    def evaluation_split(self) -> str:
        """The split a trained policy is scored on: "test" when it has episodes, else "val", else "train"."""
        counts = self.counts()
        return "test" if counts["test"] else "val" if counts["val"] else "train"

    def select(self, split: str = "train", fraction: float = 1.0) -> list[Episode]:
        """Episodes of ``split`` whose rank is below ``fraction`` (nested fractions); never empty."""
        if split not in SPLITS:
            raise SnapshotError(f"unknown split {split!r}: use one of {SPLITS}")
        if not 0 < fraction <= 1:
            raise SnapshotError(f"fraction {fraction} is outside (0, 1]: use e.g. 0.1, 0.25, 0.5 or 1")
        in_split = [e for e in self.episodes if e.split == split]
        chosen = [e for e in in_split if e.rank < fraction]
        if not chosen:
            raise SnapshotError(
                f"split {split!r} at fraction {fraction} of snapshot {self.id} has no episodes "
                f"(episodes per split: {self.counts()}): choose another split, a larger fraction, or a snapshot "
                "whose selection fills this split"
            )
        return chosen

    def verify(self) -> None:
        """Recompute the content hash; raises :class:`SnapshotError` if any file changed."""
        actual = content_hash(self.folder, self.manifest)
        if actual != self.hash:
            raise SnapshotError(f"snapshot {self.id} was altered (hash {actual[:12]} ≠ {self.hash[:12]}): rebuild it")


# --- writing ----------------------------------------------------------------------------------


def episode_rank(seed: int, episode_id: str) -> float:
    """A seeded, stable number in [0, 1) per episode: adding episodes never reshuffles the others."""
    digest = hashlib.sha256(f"{seed}:{episode_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64


def assign_splits(
    episodes: Sequence[EpisodeData],
    test_scenes: Sequence[str] = (),
    test_objects: Sequence[str] = (),
    test_fraction: float = 0.0,
    val_fraction: float = 0.0,
    seed: int = 0,
) -> list[EpisodeData]:
    """Set each episode's split: ``test`` when its scene is in ``test_scenes`` or one of its objects is
    in ``test_objects`` (the paper's protocol: novel scenes and objects) or, at random, for a
    ``test_fraction`` of the rest; then ``val`` for a ``val_fraction`` of the remaining; else ``train``.
    The draws are seeded per episode id (stable when episodes are added). Returns the episodes."""
    scenes, objects = set(test_scenes), set(test_objects)
    for ep in episodes:
        u = episode_rank(seed + 1_000_003, ep.id)  # independent of the fraction ranks
        if ep.scene in scenes or objects.intersection(ep.objects) or u < test_fraction:
            ep.split = "test"
        elif (u - test_fraction) / max(1 - test_fraction, 1e-12) < val_fraction:
            ep.split = "val"
        else:
            ep.split = "train"
    return list(episodes)


def write_snapshot(folder: str | os.PathLike, episodes: Sequence[EpisodeData], meta: dict) -> dict:
    """Write a snapshot folder (which must not exist yet, or be empty) and return its manifest.

    ``meta`` holds ``task`` ("push" | "stack"), and optionally ``id`` (default: task and hash),
    ``label_source`` ("pipeline"), ``stride`` (1), ``seed`` (0, for the fraction ranks) and any
    extra provenance (``selection``: the query that chose the demos), kept in the manifest.
    """
    folder = Path(folder)
    meta = dict(meta)
    _check_meta(meta)
    _check_episodes(episodes)
    if folder.exists() and any(folder.iterdir()):
        raise SnapshotError(f"{folder} is not empty: snapshots are immutable, write a new folder")
    seed = int(meta.pop("seed", 0))
    with staging_folder(folder) as tmp:
        entries = [_write_episode(tmp / "episodes" / ep.id, ep, episode_rank(seed, ep.id)) for ep in episodes]
        manifest = {
            "format": FORMAT,
            "id": meta.pop("id", None),
            "hash": "",
            "task": meta.pop("task"),
            "action_layout": list(ACTION_LAYOUT),
            "frame_size": SMALL,
            "stride": int(meta.pop("stride", 1)),
            "label_source": meta.pop("label_source", "pipeline"),
            "seed": seed,
            "normalisation": normalisation_stats(episodes),
            **meta,
            "episodes": entries,
        }
        manifest["hash"] = content_hash(tmp, manifest)
        manifest["id"] = manifest["id"] or f"{manifest['task']}-{manifest['hash'][:12]}"
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
        if not publish(tmp, folder):  # a reader never sees half a snapshot
            raise SnapshotError(f"{folder} was written by another writer meanwhile: snapshots are immutable")
    return manifest


def _check_meta(meta: dict) -> None:
    if meta.get("task") not in TASKS:
        raise SnapshotError(f"meta['task'] is {meta.get('task')!r}: use one of {TASKS}")
    if meta.get("label_source", "pipeline") not in LABEL_SOURCES:
        raise SnapshotError(f"meta['label_source'] is {meta['label_source']!r}: use one of {LABEL_SOURCES}")
    reserved = {"format", "hash", "action_layout", "frame_size", "normalisation", "episodes"} & set(meta)
    if reserved:
        raise SnapshotError(f"meta may not set {sorted(reserved)}: the writer computes them")


def _check_episodes(episodes: Sequence[EpisodeData]) -> None:
    if not episodes:
        raise SnapshotError("no episodes: select at least one accepted demo")
    ids = [ep.id for ep in episodes]
    if len(set(ids)) != len(ids):
        raise SnapshotError("episode ids repeat: give each episode its own id")
    for ep in episodes:
        if not ep.id or "/" in ep.id or ep.id.startswith("."):
            raise SnapshotError(f"episode id {ep.id!r} is not a plain folder name")
        if ep.split not in SPLITS:
            raise SnapshotError(f"episode {ep.id} has split {ep.split!r}: use one of {SPLITS}")
        actions = np.asarray(ep.actions)
        if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or len(actions) == 0:
            raise SnapshotError(f"episode {ep.id}: actions must be (steps ≥ 1, {ACTION_DIM}), got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise SnapshotError(f"episode {ep.id}: actions hold NaN or inf")
        if len(ep.frames) != len(actions):
            raise SnapshotError(f"episode {ep.id}: {len(ep.frames)} frames for {len(actions)} actions (one per frame)")
        if ep.actions_gt is not None and np.shape(ep.actions_gt) != actions.shape:
            raise SnapshotError(f"episode {ep.id}: actions_gt {np.shape(ep.actions_gt)} ≠ actions {actions.shape}")
        if not ep.scale > 0:
            raise SnapshotError(f"episode {ep.id}: scale must be positive, got {ep.scale}")
        if any(not 0 <= int(t) < len(actions) for t in ep.unimitated):
            raise SnapshotError(f"episode {ep.id}: unimitated steps must lie in [0, {len(actions)})")
    if not any(ep.split == "train" for ep in episodes):
        raise SnapshotError("the train split is empty: assign some episodes to 'train'")


def _write_episode(folder: Path, ep: EpisodeData, rank: float) -> dict:
    frames_dir = folder / "frames"
    frames_dir.mkdir(parents=True)
    for t, frame in enumerate(ep.frames):
        _write_frame(frames_dir / f"{t:06d}.jpg", frame, ep.id, t)
    np.save(folder / "actions.npy", np.asarray(ep.actions, dtype=np.float32), allow_pickle=False)
    if ep.actions_gt is not None:
        np.save(folder / "actions_gt.npy", np.asarray(ep.actions_gt, dtype=np.float32), allow_pickle=False)
    unimitated = {"unimitated": sorted({int(t) for t in ep.unimitated})} if len(ep.unimitated) else {}
    return {
        "id": ep.id,
        "demo_id": ep.demo_id,
        "scene": ep.scene,
        "objects": list(ep.objects),
        "split": ep.split,
        "rank": rank,
        "steps": len(ep.actions),
        "scale": float(ep.scale),
        "metric_scale_m": None if ep.metric_scale_m is None else float(ep.metric_scale_m),
        "labels": ep.labels,
        **unimitated,
    }


def _write_frame(path: Path, frame, episode_id: str, t: int) -> None:
    if isinstance(frame, str | os.PathLike):
        image = cv2.imread(str(frame), cv2.IMREAD_COLOR)
        if image is None or image.shape[:2] != (SMALL, SMALL):
            raise SnapshotError(f"episode {episode_id} frame {t}: {frame} is not a readable {SMALL}×{SMALL} image")
        if Path(frame).suffix.lower() in (".jpg", ".jpeg"):
            shutil.copyfile(frame, path)  # no second JPEG generation
            return
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        return
    frame = np.asarray(frame)
    if frame.shape != (SMALL, SMALL, 3) or frame.dtype != np.uint8:
        raise SnapshotError(
            f"episode {episode_id} frame {t}: expected RGB uint8 ({SMALL}, {SMALL}, 3), got {frame.dtype} {frame.shape}"
            " (squash frames with policy.preprocess.to_small first)"
        )
    cv2.imwrite(str(path), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])


def normalisation_stats(episodes: Sequence[EpisodeData]) -> dict:
    """Action statistics of the training episodes: per-entry mean and std, the median normalised
    step norm, and the median metric step in metres over the episodes whose metric scale is known."""
    train = [ep for ep in episodes if ep.split == "train"] or list(episodes)
    actions = np.concatenate([np.asarray(ep.actions, dtype=np.float64) for ep in train])
    norms = np.linalg.norm(actions[:, TRANSLATION], axis=1)
    metric = [
        np.linalg.norm(np.asarray(ep.actions)[:, TRANSLATION], axis=1) * ep.metric_scale_m
        for ep in train
        if ep.metric_scale_m is not None
    ]
    return {
        "action_mean": actions.mean(axis=0).round(6).tolist(),
        "action_std": actions.std(axis=0).round(6).tolist(),
        "median_step_norm": float(np.median(norms)),
        "median_metric_step_m": float(np.median(np.concatenate(metric))) if metric else None,
        "train_steps": int(len(actions)),
    }


def content_hash(folder: Path, manifest: dict) -> str:
    """sha256 over the manifest (without its id and hash) and every episode file, in sorted order."""
    h = hashlib.sha256()
    body = {k: v for k, v in manifest.items() if k not in ("id", "hash")}
    h.update(json.dumps(body, sort_keys=True).encode())
    for path in sorted((folder / "episodes").rglob("*")):
        if path.is_file():
            h.update(path.relative_to(folder).as_posix().encode() + b"\0")
            h.update(path.stat().st_size.to_bytes(8, "big"))
            with path.open("rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
    return h.hexdigest()


# --- reading ----------------------------------------------------------------------------------


def load_snapshot(folder: str | os.PathLike, verify: bool = False) -> Snapshot:
    """Read and validate a snapshot folder; ``verify=True`` also recomputes the content hash."""
    folder = Path(folder)
    path = folder / "manifest.json"
    if not path.exists():
        raise SnapshotError(f"{folder} has no manifest.json: is it a snapshot folder?")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SnapshotError(f"{path} is not valid JSON ({exc}): rebuild the snapshot") from exc
    if manifest.get("format") != FORMAT:
        raise SnapshotError(f"{folder}: format {manifest.get('format')!r}, this code reads {FORMAT!r}")
    if manifest.get("action_layout") != list(ACTION_LAYOUT):
        raise SnapshotError(
            f"{folder}: action layout {manifest.get('action_layout')} differs from core.action's {list(ACTION_LAYOUT)}:"
            " rebuild the snapshot with the current pipeline"
        )
    if manifest.get("frame_size") != SMALL:
        raise SnapshotError(f"{folder}: frame size {manifest.get('frame_size')}, policies read {SMALL}")
    episodes = tuple(_load_episode(folder, entry) for entry in manifest.get("episodes", []))
    if not episodes:
        raise SnapshotError(f"{folder}: the manifest lists no episodes: rebuild with at least one accepted demo")
    snap = Snapshot(folder=folder, manifest=manifest, episodes=episodes)
    if verify:
        snap.verify()
    return snap


def _load_episode(root: Path, entry: dict) -> Episode:
    ep_dir = root / "episodes" / entry["id"]
    actions_path = ep_dir / "actions.npy"
    if not actions_path.exists():
        raise SnapshotError(f"episode {entry['id']}: {actions_path} is missing: the snapshot is incomplete")
    # the header alone gives the shape: no need to read every array to validate
    with actions_path.open("rb") as f:
        version = np.lib.format.read_magic(f)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read_header(f)
    if shape != (entry["steps"], ACTION_DIM) or dtype != np.float32:
        raise SnapshotError(
            f"episode {entry['id']}: actions.npy is {dtype} {shape}, the manifest says float32 "
            f"({entry['steps']}, {ACTION_DIM}): rebuild the snapshot"
        )
    if not (ep_dir / "frames" / f"{entry['steps'] - 1:06d}.jpg").exists():
        raise SnapshotError(f"episode {entry['id']}: frames missing (expected {entry['steps']}): rebuild the snapshot")
    return Episode(
        id=entry["id"],
        folder=ep_dir,
        demo_id=entry.get("demo_id"),
        scene=entry.get("scene", ""),
        objects=tuple(entry.get("objects", [])),
        split=entry["split"],
        rank=float(entry["rank"]),
        steps=int(entry["steps"]),
        scale=float(entry["scale"]),
        metric_scale_m=entry.get("metric_scale_m"),
        labels=entry.get("labels", {}),
        unimitated=tuple(int(t) for t in entry.get("unimitated", ())),
    )
