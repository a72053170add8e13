"""The LeRobot v3.0 export (workers/datasets/lerobot.py): a tiny synthetic snapshot is exported and read
back; the schema follows LeRobot's, actions round-trip exactly, frames within the video codec's error,
indices and offsets agree, stats match numpy, and bad input is refused. No services needed."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from core.action import ACTION_LAYOUT
from core.video import frames as decode_frames
from policy.snapshot import EpisodeData, load_snapshot, write_snapshot
from workers.datasets import lerobot
from workers.datasets.lerobot import LeRobotExportError, export_lerobot, image_stats, read_lerobot

LENGTHS = (12, 7, 20)
SPLITS = ("train", "val", "test")
KEY = "observation.images.wrist"
# mean absolute error (0–255 scale) between a snapshot's JPEG frames and the frames decoded from the
# export's H.264 video (crf 18, yuv420p); measured ≈ 1.6 on this content, about 1.8 at worst per frame
FRAME_MAE = 3.0
FRAME_MAE_WORST = 4.0


def synthetic_frames(n: int, k: int) -> np.ndarray:
    """Gradients and a moving square: structured content that survives compression recognisably."""
    yy, xx = np.mgrid[0:240, 0:240]
    out = np.zeros((n, 240, 240, 3), np.uint8)
    for t in range(n):
        out[t, ..., 0] = (xx + 5 * t) % 256
        out[t, ..., 1] = yy
        out[t, ..., 2] = 60 * k + 20
        y0 = 30 + 5 * t
        out[t, y0 : y0 + 50, 40 + 30 * k : 90 + 30 * k] = (250, 240, 30)
    return out


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    rng = np.random.default_rng(7)
    episodes = []
    for k, n in enumerate(LENGTHS):
        actions = rng.normal(size=(n, 10)).astype(np.float32)
        actions[:, 9] = rng.integers(0, 2, n)
        episodes.append(
            EpisodeData(
                id=f"ep{k}",
                frames=synthetic_frames(n, k),
                actions=actions,
                split=SPLITS[k],
                scene=f"room{k}",
                objects=["box", "mug"][: k + 1],
                demo_id=100 + k,
            )
        )
    folder = tmp_path_factory.mktemp("snap") / "push"
    write_snapshot(folder, episodes, {"task": "push"})
    return folder


@pytest.fixture(scope="module")
def exported(snapshot, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "lerobot"
    calls = []
    result = export_lerobot(
        snapshot, out, fps=10.0, success={"ep0": True, "ep1": False}, progress=lambda f, m: calls.append((f, m))
    )
    assert result == out
    return out, read_lerobot(out), calls


def test_info_json_follows_v30(exported):
    out, ds, _ = exported
    info = ds["info"]
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(LENGTHS) and info["total_tasks"] == 1
    assert info["fps"] == 10 and info["robot_type"] == lerobot.ROBOT_TYPE
    assert info["splits"] == {"train": "0:3"}
    assert info["chunks_size"] == 1000 and info["data_files_size_in_mb"] == 100
    assert info["video_files_size_in_mb"] == 200
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    f = info["features"]
    assert set(f) == {KEY, "action", "timestamp", "frame_index", "episode_index", "index", "task_index", "next.success"}
    assert f[KEY]["dtype"] == "video" and f[KEY]["shape"] == [240, 240, 3]
    assert f[KEY]["names"] == ["height", "width", "channels"]
    assert f[KEY]["info"]["video.codec"] == "h264" and f[KEY]["info"]["video.pix_fmt"] == "yuv420p"
    assert f[KEY]["info"]["video.fps"] == 10
    assert f["action"] == {"dtype": "float32", "shape": [10], "names": list(ACTION_LAYOUT)}
    assert f["timestamp"]["dtype"] == "float32" and f["next.success"]["dtype"] == "bool"
    for name in ("frame_index", "episode_index", "index", "task_index"):
        assert f[name] == {"dtype": "int64", "shape": [1], "names": None}
    for rel in (
        "data/chunk-000/file-000.parquet",
        "videos/observation.images.wrist/chunk-000/file-000.mp4",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/tasks.parquet",
        "meta/stats.json",
    ):
        assert (out / rel).is_file(), rel
    assert not list(out.parent.glob(".*partial"))  # the temporary folder was renamed


def test_parquet_columns_and_dtypes(exported):
    out, _, _ = exported
    schema = pq.read_schema(out / "data/chunk-000/file-000.parquet")
    assert schema.names == [
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "next.success",
    ]
    assert schema.field("action").type == pa.list_(pa.float32())
    assert schema.field("timestamp").type == pa.float32()
    for name in ("frame_index", "episode_index", "index", "task_index"):
        assert schema.field(name).type == pa.int64()
    assert schema.field("next.success").type == pa.bool_()

    ep_schema = pq.read_schema(out / "meta/episodes/chunk-000/file-000.parquet")
    for name in (
        "episode_index",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        f"videos/{KEY}/chunk_index",
        f"videos/{KEY}/file_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    ):
        assert ep_schema.field(name).type == pa.int64(), name
    for name in (f"videos/{KEY}/from_timestamp", f"videos/{KEY}/to_timestamp"):
        assert ep_schema.field(name).type == pa.float64()
    assert ep_schema.field("tasks").type == pa.list_(pa.string())
    for feature in ("action", "timestamp", KEY):
        for stat in lerobot.STAT_KEYS:
            assert f"stats/{feature}/{stat}" in ep_schema.names

    tasks = pq.read_table(out / "meta/tasks.parquet")
    assert tasks.to_pylist() == [{"task_index": 0, "task": lerobot.TASK_TEXT["push"]}]
    # pandas (as LeRobot reads it) takes the task text as the index
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_actions_round_trip_exactly_and_indices_agree(exported, snapshot):
    _, ds, _ = exported
    snap = load_snapshot(snapshot)
    frames, episodes = ds["frames"], ds["episodes"]
    expected = np.concatenate([e.actions() for e in snap.episodes])
    assert frames["action"].dtype == np.float32
    np.testing.assert_array_equal(frames["action"], expected)
    n = sum(LENGTHS)
    np.testing.assert_array_equal(frames["index"], np.arange(n))
    np.testing.assert_array_equal(frames["episode_index"], np.repeat(np.arange(3), LENGTHS))
    np.testing.assert_array_equal(frames["frame_index"], np.concatenate([np.arange(m) for m in LENGTHS]))
    np.testing.assert_allclose(frames["timestamp"], frames["frame_index"] / 10.0, atol=1e-6)
    assert (frames["task_index"] == 0).all()

    start = 0
    for k, (ep, m) in enumerate(zip(episodes, LENGTHS, strict=True)):
        assert ep["episode_index"] == k and ep["length"] == m and ep["tasks"] == [lerobot.TASK_TEXT["push"]]
        assert (ep["dataset_from_index"], ep["dataset_to_index"]) == (start, start + m)
        rows = frames["episode_index"] == k
        assert frames["index"][rows].min() == start and frames["index"][rows].max() == start + m - 1
        assert ep[f"videos/{KEY}/from_timestamp"] == pytest.approx(start / 10)
        assert ep[f"videos/{KEY}/to_timestamp"] == pytest.approx((start + m) / 10)
        assert (ep["data/chunk_index"], ep["data/file_index"]) == (0, 0)
        assert ep["demoat/episode_id"] == f"ep{k}" and ep["demoat/split"] == SPLITS[k]
        assert ep["demoat/scene"] == f"room{k}" and ep["demoat/demo_id"] == 100 + k
        start += m
    assert ds["demoat"]["snapshot_hash"] == snap.hash
    assert ds["demoat"]["splits"] == {"train": [0], "val": [1], "test": [2]}


def test_frames_round_trip_within_codec_tolerance(exported, snapshot):
    out, ds, _ = exported
    snap = load_snapshot(snapshot)
    original = np.concatenate([np.stack([e.frame(t) for t in range(e.steps)]) for e in snap.episodes])
    images = ds["images"]
    assert images.shape == original.shape and images.dtype == np.uint8
    err = np.abs(images.astype(np.int16) - original.astype(np.int16)).mean(axis=(1, 2, 3))
    assert err.mean() < FRAME_MAE and err.max() < FRAME_MAE_WORST
    # frames stay in order: each decoded frame is nearest to its own original among its episode's frames
    for k in range(3):
        rows = np.flatnonzero(ds["frames"]["episode_index"] == k)
        d = np.abs(images[rows, None].astype(np.int16) - original[None, rows].astype(np.int16)).mean(axis=(2, 3, 4))
        np.testing.assert_array_equal(d.argmin(axis=1), np.arange(len(rows)))
    # presentation times are index / fps, as a LeRobot loader seeks from_timestamp + timestamp
    times = [t for _, t, _ in decode_frames(out / "videos" / KEY / "chunk-000/file-000.mp4")]
    np.testing.assert_allclose(times, np.arange(sum(LENGTHS)) / 10, atol=1e-4)


def test_next_success_marks_last_frame_of_successful_episodes(exported):
    _, ds, _ = exported
    success = ds["frames"]["next.success"]
    assert success.dtype == bool
    assert np.flatnonzero(success).tolist() == [LENGTHS[0] - 1]  # ep0 succeeded; ep1 failed; ep2 unknown
    assert [e["demoat/success"] for e in ds["episodes"]] == [True, False, None]


def test_stats_match_numpy(exported, snapshot):
    _, ds, _ = exported
    stats = ds["stats"]
    assert set(stats) == {
        KEY,
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "next.success",
    }
    for feature in stats.values():
        assert set(feature) == set(lerobot.STAT_KEYS)
    a = np.concatenate([e.actions() for e in load_snapshot(snapshot).episodes]).astype(np.float64)
    s = stats["action"]
    np.testing.assert_allclose(s["min"], a.min(0))
    np.testing.assert_allclose(s["max"], a.max(0))
    np.testing.assert_allclose(s["mean"], a.mean(0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s["std"], a.std(0), rtol=1e-12)
    assert s["count"] == [sum(LENGTHS)]
    for name, q in lerobot.QUANTILES.items():
        np.testing.assert_allclose(s[name], np.quantile(a, q, axis=0), rtol=1e-12, atol=1e-12)
    assert stats["frame_index"]["max"] == [max(LENGTHS) - 1] and stats["index"]["count"] == [sum(LENGTHS)]
    img = stats[KEY]
    assert np.shape(img["mean"]) == (3, 1, 1) and img["count"] == [sum(LENGTHS)]  # < 100 frames: all sampled
    assert all(0 <= v <= 1 for k in ("min", "max", "mean", "q01", "q99") for v in np.ravel(img[k]))
    # per-episode stats sit in the episodes table
    ep0 = ds["episodes"][0]
    np.testing.assert_allclose(ep0["stats/action/mean"], a[: LENGTHS[0]].mean(0), rtol=1e-12, atol=1e-12)


def test_image_stats_from_histograms_match_numpy():
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, size=(5, 17, 19, 3), dtype=np.uint8)
    hist = sum(lerobot._channel_histograms(p) for p in pixels)
    got = image_stats(hist, len(pixels))
    flat = pixels.reshape(-1, 3).astype(np.float64) / 255
    np.testing.assert_allclose(np.ravel(got["mean"]), flat.mean(0), rtol=1e-12)
    np.testing.assert_allclose(np.ravel(got["std"]), flat.std(0), rtol=1e-12)
    np.testing.assert_allclose(np.ravel(got["min"]), flat.min(0))
    for name, q in lerobot.QUANTILES.items():
        np.testing.assert_allclose(np.ravel(got[name]), np.quantile(flat, q, axis=0), rtol=1e-12)
    assert got["count"].tolist() == [5]


def test_progress_is_reported(exported):
    _, _, calls = exported
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(calls) >= 3


def test_video_files_roll_over_at_the_size_limit(snapshot, exported, tmp_path):
    out = export_lerobot(snapshot, tmp_path / "small", video_files_size_in_mb=1e-6)
    ds = read_lerobot(out)
    eps = ds["episodes"]
    assert [e[f"videos/{KEY}/file_index"] for e in eps] == [0, 1, 2]
    assert all(e[f"videos/{KEY}/from_timestamp"] == 0.0 for e in eps)
    assert (out / "videos" / KEY / "chunk-000/file-002.mp4").is_file()
    _, one_file, _ = exported
    err = np.abs(ds["images"].astype(np.int16) - one_file["images"].astype(np.int16)).mean()
    assert err < FRAME_MAE  # the same frames, decoded from three files
    assert "next.success" not in ds["frames"] and "next.success" not in ds["info"]["features"]


def test_bad_input_is_refused(snapshot, tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    with pytest.raises(ValueError, match="not an empty folder"):
        export_lerobot(snapshot, full)
    assert [p.name for p in full.iterdir()] == ["keep.txt"]

    not_snapshot = tmp_path / "not_snapshot"
    not_snapshot.mkdir()
    with pytest.raises(ValueError, match="no manifest.json"):
        export_lerobot(not_snapshot, tmp_path / "out")
    assert not (tmp_path / "out").exists()

    with pytest.raises(ValueError, match="lacks"):
        export_lerobot(snapshot, tmp_path / "out", success={"nope": True})
    with pytest.raises(ValueError, match="fps"):
        export_lerobot(snapshot, tmp_path / "out", fps=0)
    with pytest.raises(LeRobotExportError, match="no meta/info.json"):
        read_lerobot(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full", "not_snapshot"]  # nothing left behind


def test_export_into_an_existing_empty_folder(snapshot, tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    export_lerobot(snapshot, out, fps=15)
    info = read_lerobot(out, decode_video=False)["info"]
    assert info["fps"] == 15 and info["features"][KEY]["info"]["video.fps"] == 15
