"""Export a dataset snapshot to the LeRobot dataset **v3.0** layout, and read one back.

We follow LeRobot's format (``codebase_version`` "v3.0") without depending on the ``lerobot`` package
(it needs Python ≥ 3.12 and another torch). An export is a folder::

    meta/info.json                                            format version, fps, features, path templates
    meta/stats.json                                           per feature: min max mean std count q01 q10 q50 q90 q99
    meta/tasks.parquet                                        task text (index "task") → task_index
    meta/episodes/chunk-000/file-000.parquet                  one row per episode: offsets, files, stats, our split
    meta/demoat.json                                          ours: the snapshot's id, hash and normalisation
    data/chunk-000/file-000.parquet                           one row per frame: action, indices, timestamp
    videos/observation.images.wrist/chunk-000/file-000.mp4    every episode's frames, concatenated (H.264)

Many episodes share one file; a new file starts at an episode boundary once the current one holds
``data_files_size_in_mb`` (parquet) or ``video_files_size_in_mb`` (mp4), and a new chunk after
``chunks_size`` files, as LeRobot does. docs/datasets.md describes the features and the mapping
from a snapshot.

Example::

    out = export_lerobot("snapshots/push-1a2b", "exports/push-1a2b", fps=10, success={"e3": True})
    ds = read_lerobot(out)
    ds["info"]["total_frames"], ds["frames"]["action"].shape, ds["images"].shape
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from core.action import ACTION_DIM, ACTION_LAYOUT
from core.frames import SMALL
from core.staging import publish, staging_folder
from core.video import frames as decode_frames
from policy.snapshot import Episode, Snapshot, load_snapshot

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "reacher_grabber"  # the hand-held grabber of the demonstrations, also the robot's end-effector
IMAGE_KEY = "observation.images.wrist"  # the camera rides on the grabber's stick, like a wrist camera
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's defaults
VIDEO_FILES_SIZE_IN_MB = 200

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
OURS_PATH = "meta/demoat.json"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = EPISODES_DIR + "/" + CHUNK_FILE + ".parquet"

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILES)

# our task names → the text LeRobot stores per task (policies conditioned on language read it)
TASK_TEXT = {
    "push": "push the object to the target",
    "stack": "stack the held object on the other object",
}

VIDEO_CODEC = "h264"  # libx264, yuv420p: decodable everywhere (LeRobot's default is AV1, rarely hardware-decoded)
VIDEO_PIX_FMT = "yuv420p"
VIDEO_CRF = 18  # near-transparent at 240×240 (docs/datasets.md gives the round-trip error)
VIDEO_GOP = 2  # a keyframe every 2 frames, as LeRobot encodes, so a training loader seeks cheaply

Progress = Callable[[float, str], None]


class LeRobotExportError(ValueError):
    """An export that cannot be written or read; the message says what to change."""


# --- export -----------------------------------------------------------------------------------


def export_lerobot(
    snapshot_folder: str | os.PathLike,
    out_folder: str | os.PathLike,
    *,
    fps: float = 10.0,
    success: dict[str, bool] | None = None,
    progress: Progress | None = None,
    data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
    video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
) -> Path:
    """Write the snapshot at ``snapshot_folder`` as a LeRobot v3.0 dataset in ``out_folder``.

    ``out_folder`` must not exist or be empty; the export is written beside it and renamed at the
    end, so a reader never sees half of one. ``fps`` is the frame rate the frames are played at
    (``timestamp = frame_index / fps``). ``success`` maps episode ids to outcomes (closed-loop
    evaluations): when given, a ``next.success`` column is true on the last frame of each successful
    episode (an episode it does not name counts as unknown: false in ``next.success``, null in the
    episodes' ``demoat/success``). ``progress(fraction, message)`` is called as episodes are encoded.
    Returns ``out_folder``.
    """
    out = Path(out_folder)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise LeRobotExportError(f"{out} is not an empty folder: export to a new folder (nothing was written)")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise LeRobotExportError(f"fps must be a positive number, got {fps!r}")
    try:
        snap = load_snapshot(snapshot_folder, verify=True)
    except ValueError as exc:
        raise LeRobotExportError(f"cannot export {snapshot_folder}: {exc}") from exc
    if snap.task not in TASK_TEXT:
        raise LeRobotExportError(f"snapshot task {snap.task!r} has no description: use one of {sorted(TASK_TEXT)}")
    if success is not None:
        unknown = sorted(set(success) - {e.id for e in snap.episodes})
        if unknown:
            raise LeRobotExportError(f"success names episodes that the snapshot lacks: {unknown[:5]}")
    with staging_folder(out) as tmp:
        _write(
            snap,
            tmp,
            float(fps),
            success,
            progress or (lambda f, m: None),
            data_files_size_in_mb,
            video_files_size_in_mb,
        )
        if not publish(tmp, out):
            raise LeRobotExportError(f"{out} was written by another export meanwhile (this one was discarded)")
    return out


def _write(
    snap: Snapshot,
    root: Path,
    fps: float,
    success: dict[str, bool] | None,
    progress: Progress,
    data_mb: float,
    video_mb: float,
) -> None:
    task = TASK_TEXT[snap.task]
    data = _DataFiles(root, data_mb)
    video = _VideoFiles(root, IMAGE_KEY, fps, video_mb)
    episodes, columns, image_hist, image_count = [], [], np.zeros((3, 256), np.int64), 0
    start, total = 0, sum(e.steps for e in snap.episodes)
    try:
        for k, ep in enumerate(snap.episodes):
            succeeded = None if success is None or ep.id not in success else bool(success[ep.id])
            cols = _frame_columns(ep.actions(), k, start, fps, None if success is None else bool(succeeded))
            chunk, file, from_ts = video.begin_episode()
            hist, sampled = np.zeros((3, 256), np.int64), set(sample_indices(ep.steps))
            for t in range(ep.steps):
                rgb = ep.frame(t)
                video.add(rgb)
                if t in sampled:
                    hist += _channel_histograms(rgb)
            ep_stats = {key: numeric_stats(v) for key, v in cols.items()}
            ep_stats[IMAGE_KEY] = image_stats(hist, len(sampled))
            image_hist, image_count = image_hist + hist, image_count + len(sampled)
            columns.append(cols)
            episodes.append(
                {
                    "episode_index": k,
                    "tasks": [task],
                    "length": ep.steps,
                    **dict(zip(("data/chunk_index", "data/file_index"), data.add(cols), strict=True)),
                    "dataset_from_index": start,
                    "dataset_to_index": start + ep.steps,
                    f"videos/{IMAGE_KEY}/chunk_index": chunk,
                    f"videos/{IMAGE_KEY}/file_index": file,
                    f"videos/{IMAGE_KEY}/from_timestamp": from_ts,
                    f"videos/{IMAGE_KEY}/to_timestamp": video.time_in_file(),
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                    **{f"stats/{key}/{s}": _as_list(v) for key, st in ep_stats.items() for s, v in st.items()},
                    **_our_columns(ep, succeeded),
                }
            )
            start += ep.steps
            progress(start / total, f"episode {k + 1}/{len(snap.episodes)} ({start}/{total} frames)")
    finally:
        video.close()
    data.close()

    frames_all = {key: np.concatenate([c[key] for c in columns]) for key in columns[0]}
    stats = {key: numeric_stats(v) for key, v in frames_all.items()}
    stats[IMAGE_KEY] = image_stats(image_hist, image_count)
    _write_json(root / STATS_PATH, {key: {s: _as_list(v) for s, v in st.items()} for key, st in stats.items()})
    _write_episodes(root / EPISODES_PATH.format(chunk_index=0, file_index=0), episodes)
    _write_tasks(root / TASKS_PATH, {task: 0})
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes),
        "total_frames": start,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": data_mb,
        "video_files_size_in_mb": video_mb,
        "fps": _json_fps(fps),
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": _features(fps, success is not None),
    }
    _write_json(root / INFO_PATH, info)
    _write_json(root / OURS_PATH, _provenance(snap, episodes))
    progress(1.0, f"exported {len(episodes)} episodes, {start} frames")


def _frame_columns(actions: np.ndarray, k: int, start: int, fps: float, succeeded: bool | None) -> dict:
    """One episode's rows of the frame table; ``next.success`` only when outcomes were given."""
    n = len(actions)
    frame_index = np.arange(n, dtype=np.int64)
    cols = {
        "action": actions.astype(np.float32),
        "timestamp": (frame_index / fps).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.full(n, k, np.int64),
        "index": start + frame_index,
        "task_index": np.zeros(n, np.int64),
    }
    if succeeded is not None:
        cols["next.success"] = (frame_index == n - 1) & succeeded
    return cols


def _our_columns(ep: Episode, succeeded: bool | None) -> dict:
    """The snapshot's per-episode facts, kept beside LeRobot's columns (LeRobot ignores unknown ones)."""
    return {
        "demoat/episode_id": ep.id,
        "demoat/split": ep.split,
        "demoat/scene": ep.scene,
        "demoat/objects": list(ep.objects),
        "demoat/demo_id": ep.demo_id,
        "demoat/rank": ep.rank,
        "demoat/scale": ep.scale,
        "demoat/metric_scale_m": ep.metric_scale_m,
        "demoat/success": succeeded,
    }


def _provenance(snap: Snapshot, episodes: list[dict]) -> dict:
    return {
        "snapshot_id": snap.id,
        "snapshot_hash": snap.hash,
        "task": snap.task,
        "label_source": snap.manifest.get("label_source"),
        "stride": snap.manifest.get("stride"),
        "action_layout": list(ACTION_LAYOUT),
        "normalisation": snap.normalisation,
        "splits": {
            s: [e["episode_index"] for e in episodes if e["demoat/split"] == s] for s in ("train", "val", "test")
        },
    }


def _features(fps: float, with_success: bool) -> dict:
    scalar = {"shape": [1], "names": None}
    features = {
        IMAGE_KEY: {
            "dtype": "video",
            "shape": [SMALL, SMALL, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": SMALL,
                "video.width": SMALL,
                "video.codec": VIDEO_CODEC,
                "video.pix_fmt": VIDEO_PIX_FMT,
                "video.is_depth_map": False,
                "video.fps": _json_fps(fps),
                "video.channels": 3,
                "has_audio": False,
            },
        },
        "action": {"dtype": "float32", "shape": [ACTION_DIM], "names": list(ACTION_LAYOUT)},
        "timestamp": {"dtype": "float32", **scalar},
        "frame_index": {"dtype": "int64", **scalar},
        "episode_index": {"dtype": "int64", **scalar},
        "index": {"dtype": "int64", **scalar},
        "task_index": {"dtype": "int64", **scalar},
    }
    if with_success:
        features["next.success"] = {"dtype": "bool", **scalar}
    return features


def _json_fps(fps: float) -> int | float:
    return int(fps) if float(fps).is_integer() else float(fps)


# --- files ------------------------------------------------------------------------------------


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    return (chunk + 1, 0) if file + 1 >= CHUNKS_SIZE else (chunk, file + 1)


class _DataFiles:
    """Frame rows into ``data/chunk-*/file-*.parquet``; a new file once the current one holds the limit."""

    def __init__(self, root: Path, limit_mb: float):
        self.root, self.limit = root, limit_mb * 1024**2
        self.chunk, self.file, self.pending, self.bytes = 0, 0, [], 0

    def add(self, cols: dict[str, np.ndarray]) -> tuple[int, int]:
        if self.pending and self.bytes >= self.limit:
            self._flush()
            self.chunk, self.file = _next_file(self.chunk, self.file)
        table = _frame_table(cols)
        self.pending.append(table)
        self.bytes += table.nbytes
        return self.chunk, self.file

    def _flush(self) -> None:
        path = self.root / DATA_PATH.format(chunk_index=self.chunk, file_index=self.file)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(self.pending), path)
        self.pending, self.bytes = [], 0

    def close(self) -> None:
        if self.pending:
            self._flush()


def _frame_table(cols: dict[str, np.ndarray]) -> pa.Table:
    arrays = {}
    for key, v in cols.items():
        if v.ndim == 2:  # a vector per frame: list<float32>, as LeRobot's Sequence features are stored
            arrays[key] = pa.ListArray.from_arrays(
                np.arange(0, v.size + 1, v.shape[1], dtype=np.int32), pa.array(v.reshape(-1))
            )
        else:
            arrays[key] = pa.array(v)
    return pa.table(arrays)


class _VideoFiles:
    """Frames into ``videos/<key>/chunk-*/file-*.mp4`` (H.264, yuv420p, pts = frame number in the file);
    a new file starts at an episode boundary once the current one holds the limit."""

    def __init__(self, root: Path, key: str, fps: float, limit_mb: float):
        self.root, self.key, self.limit = root, key, limit_mb * 1024**2
        self.rate = Fraction(fps).limit_denominator(1001)
        self.chunk, self.file = 0, -1
        self.container = self.stream = None
        self.frames_in_file, self.bytes = 0, 0

    def begin_episode(self) -> tuple[int, int, float]:
        """Where the next episode goes: ``(chunk_index, file_index, from_timestamp)``."""
        if self.container is None or self.bytes >= self.limit:
            self._close_file()
            self.chunk, self.file = (0, 0) if self.file < 0 else _next_file(self.chunk, self.file)
            path = self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk, file_index=self.file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.container = av.open(str(path), "w")
            self.stream = self.container.add_stream(
                "libx264",
                rate=self.rate,
                options={"crf": str(VIDEO_CRF), "g": str(VIDEO_GOP), "preset": "medium"},
            )
            self.stream.width = self.stream.height = SMALL
            self.stream.pix_fmt = VIDEO_PIX_FMT
            self.stream.codec_context.time_base = 1 / self.rate
            self.frames_in_file, self.bytes = 0, 0
        return self.chunk, self.file, self.time_in_file()

    def time_in_file(self) -> float:
        """Seconds of video in the current file: the next frame's presentation time."""
        return float(self.frames_in_file / self.rate)

    def add(self, rgb: np.ndarray) -> None:
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts, frame.time_base = self.frames_in_file, 1 / self.rate
        self._mux(self.stream.encode(frame))
        self.frames_in_file += 1

    def _mux(self, packets) -> None:
        for packet in packets:
            self.bytes += packet.size
            self.container.mux(packet)

    def _close_file(self) -> None:
        if self.container is not None:
            self._mux(self.stream.encode(None))
            self.container.close()
            self.container = self.stream = None

    def close(self) -> None:
        self._close_file()


def _write_episodes(path: Path, rows: list[dict]) -> None:
    types = {
        "demoat/demo_id": pa.int64(),
        "demoat/metric_scale_m": pa.float64(),
        "demoat/success": pa.bool_(),
        "tasks": pa.list_(pa.string()),
        "demoat/objects": pa.list_(pa.string()),
    }
    table = pa.table({key: pa.array([r[key] for r in rows], type=types.get(key)) for key in rows[0]})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_tasks(path: Path, tasks: dict[str, int]) -> None:
    """LeRobot reads tasks.parquet with pandas and wants the task text as the index: write the pandas
    metadata that makes the ``task`` column that index, so no pandas is needed here."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("task", pa.string())], metadata={"pandas": json.dumps(pandas_meta)}
    )
    table = pa.table({"task_index": list(tasks.values()), "task": list(tasks)}, schema=schema)
    pq.write_table(table, path)


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=4, ensure_ascii=False))


# --- statistics -------------------------------------------------------------------------------


def sample_indices(n: int) -> list[int]:
    """The frames of an n-frame episode whose pixels enter the image statistics: every frame up to 100,
    then about ``n ** 0.75`` evenly spaced (at most 10,000), LeRobot's sampling rule."""
    count = n if n < 100 else max(100, min(int(n**0.75), 10_000))
    return sorted(set(np.round(np.linspace(0, n - 1, count)).astype(int).tolist()))


def numeric_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """min, max, mean, std (population), count and the quantiles of ``values`` ``(frames[, dims])`` per
    dimension, exact (numpy's linear quantiles); a scalar feature gives arrays of shape (1,)."""
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(len(x), -1)
    stats = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0), "count": np.array([len(x)])}
    stats.update({name: np.quantile(x, q, axis=0) for name, q in QUANTILES.items()})
    return stats


def _channel_histograms(rgb: np.ndarray) -> np.ndarray:
    return np.stack([np.bincount(rgb[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.int64)


def image_stats(hist: np.ndarray, frames: int) -> dict[str, np.ndarray]:
    """Per-channel stats of pixel values scaled to [0, 1], from ``(3, 256)`` histograms of uint8 values,
    exact over the sampled pixels (the quantiles are numpy's linear ones); shapes ``(3, 1, 1)`` as
    LeRobot keeps them, ``count`` the number of sampled frames."""
    values = np.arange(256) / 255.0
    out = {k: np.zeros(3) for k in ("min", "max", "mean", "std", *QUANTILES)}
    for c in range(3):
        h = hist[c]
        n = h.sum()
        present = np.flatnonzero(h)
        out["min"][c], out["max"][c] = values[present[0]], values[present[-1]]
        mean = (h * values).sum() / n
        out["mean"][c], out["std"][c] = mean, math.sqrt((h * (values - mean) ** 2).sum() / n)
        cum = np.cumsum(h)
        for name, q in QUANTILES.items():
            pos = q * (n - 1)
            lo, hi = math.floor(pos), math.ceil(pos)
            v_lo, v_hi = (values[np.searchsorted(cum, k, side="right")] for k in (lo, hi))
            out[name][c] = v_lo + (pos - lo) * (v_hi - v_lo)
    stats = {k: v.reshape(3, 1, 1) for k, v in out.items()}
    stats["count"] = np.array([frames])
    return stats


def _as_list(v):
    return np.asarray(v).tolist()


# --- reading ----------------------------------------------------------------------------------


def read_lerobot(folder: str | os.PathLike, *, decode_video: bool = True) -> dict:
    """Read a LeRobot v3.0 export: ``info`` (info.json), ``stats`` (stats.json), ``tasks``
    (text → task_index), ``episodes`` (a dict per episode row), ``frames`` (column → array, in global
    ``index`` order; vectors as ``(frames, dims)``) and, unless ``decode_video=False``, ``images``:
    the camera frames decoded from the videos, RGB uint8 ``(frames, H, W, 3)`` in the same order.
    Meant for tests and for checking an export; it holds everything in memory."""
    root = Path(folder)
    info_path = root / INFO_PATH
    if not info_path.exists():
        raise LeRobotExportError(f"{root} has no {INFO_PATH}: is it a LeRobot dataset folder?")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise LeRobotExportError(f"{root}: codebase_version {info.get('codebase_version')!r}, this reads v3.0")
    tasks_table = pq.read_table(root / TASKS_PATH)
    tasks = dict(zip(tasks_table["task"].to_pylist(), tasks_table["task_index"].to_pylist(), strict=True))
    episodes = _read_rows(sorted((root / EPISODES_DIR).glob("chunk-*/file-*.parquet")))
    episodes.sort(key=lambda e: e["episode_index"])
    data_files = sorted({(e["data/chunk_index"], e["data/file_index"]) for e in episodes})
    table = pa.concat_tables(
        [pq.read_table(root / info["data_path"].format(chunk_index=c, file_index=f)) for c, f in data_files]
    )
    frames = {}
    for name in table.column_names:
        col = table[name].combine_chunks()
        if pa.types.is_list(col.type):
            frames[name] = col.flatten().to_numpy().reshape(len(col), -1)
        else:
            frames[name] = col.to_numpy(zero_copy_only=False)
    order = np.argsort(frames["index"], kind="stable")
    frames = {k: v[order] for k, v in frames.items()}
    out = {
        "info": info,
        "stats": json.loads((root / STATS_PATH).read_text()),
        "tasks": tasks,
        "episodes": episodes,
        "frames": frames,
    }
    if decode_video:
        fps = float(info["fps"])
        for key, feature in info["features"].items():
            if feature["dtype"] == "video":
                out["images" if key == IMAGE_KEY else key] = _decode(root, info, key, episodes, fps)
    ours = root / OURS_PATH
    if ours.exists():
        out["demoat"] = json.loads(ours.read_text())
    return out


def _read_rows(paths: list[Path]) -> list[dict]:
    rows = []
    for path in paths:
        rows += pq.read_table(path).to_pylist()
    return rows


def _decode(root: Path, info: dict, key: str, episodes: list[dict], fps: float) -> np.ndarray:
    """Each episode's frames: those of its file whose time lies in [from_timestamp, to_timestamp)."""
    tol = 0.25 / fps
    decoded: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    parts = []
    for ep in episodes:
        where = (ep[f"videos/{key}/chunk_index"], ep[f"videos/{key}/file_index"])
        if where not in decoded:
            path = root / info["video_path"].format(video_key=key, chunk_index=where[0], file_index=where[1])
            got = list(decode_frames(path))
            decoded[where] = (np.array([t for _, t, _ in got]), np.stack([img for _, _, img in got]))
        times, images = decoded[where]
        lo, hi = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
        chosen = images[(times >= lo - tol) & (times < hi - tol)]
        if len(chosen) != ep["length"]:
            raise LeRobotExportError(
                f"episode {ep['episode_index']}: {len(chosen)} video frames in [{lo}, {hi}) s of {key}, "
                f"expected {ep['length']}: the export is damaged, export again"
            )
        parts.append(chosen)
    return np.concatenate(parts)
