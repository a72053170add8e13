"""Folders written whole by several writers at once: snapshots, the dataset cache, fetched policies.

Each writer stages in a folder of its own: one never deletes another's half-written files (the
fixed ``<dest>.partial`` the writers shared until session 25 let it), a cache written twice at once
ends up one good copy, and an immutable folder written twice keeps the first and says so."""

from __future__ import annotations

import hashlib
import http.server
import io
import tarfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from core.staging import publish, staging_folder
from policy.snapshot import SnapshotError, load_snapshot, write_snapshot
from policy.synthetic import synthetic_episodes


def other_writers_staging(dest: Path) -> list[Path]:
    """Half-written folders of writers still at work beside ``dest``, under both names they use."""
    folders = [dest.with_name(dest.name + ".partial"), dest.with_name(f".{dest.name}.other.partial")]
    for f in folders:
        f.mkdir(parents=True)
        (f / "half-written.bin").write_bytes(b"\0" * 64)
    return folders


def run_together(fn, n: int = 4) -> list:
    """``fn()`` in ``n`` threads started at one barrier; each result, or the exception it raised."""
    barrier = threading.Barrier(n)

    def one():
        barrier.wait()
        try:
            return fn()
        except Exception as exc:  # noqa: BLE001 - the test looks at what each writer got
            return exc

    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(lambda _: one(), range(n)))


def test_publish_moves_a_folder_into_an_empty_place_and_not_over_a_full_one(tmp_path):
    dest = tmp_path / "out"
    with staging_folder(dest) as tmp:
        (tmp / "a").write_text("first")
        assert publish(tmp, dest)
    assert (dest / "a").read_text() == "first"
    with staging_folder(dest) as tmp:
        (tmp / "a").write_text("second")
        assert not publish(tmp, dest)
        assert (tmp / "a").read_text() == "second"  # left where it was, for the caller to judge
    assert (dest / "a").read_text() == "first"
    empty = tmp_path / "empty"
    empty.mkdir()
    with staging_folder(empty) as tmp:
        (tmp / "b").write_text("x")
        assert publish(tmp, empty)
    assert (empty / "b").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "out"]  # no staging left behind


def test_a_failed_writer_leaves_nothing_behind(tmp_path):
    dest = tmp_path / "out"
    with pytest.raises(RuntimeError), staging_folder(dest) as tmp:
        (tmp / "a").write_text("half")
        raise RuntimeError("the writer died")
    assert list(tmp_path.iterdir()) == []


def test_writing_a_snapshot_leaves_other_writers_half_written_folders_alone(tmp_path):
    folder = tmp_path / "snap"
    others = other_writers_staging(folder)
    write_snapshot(folder, synthetic_episodes(2, steps=6, splits=("train",)), {"task": "push"})
    assert load_snapshot(folder, verify=True).task == "push"
    assert all((f / "half-written.bin").exists() for f in others)


def test_one_snapshot_written_by_four_writers_at_once_is_one_good_snapshot(tmp_path):
    folder = tmp_path / "snap"
    episodes = synthetic_episodes(3, steps=8, splits=("train", "val"))
    got = run_together(lambda: write_snapshot(folder, episodes, {"task": "push"}))
    manifests = [g for g in got if isinstance(g, dict)]
    refused = [g for g in got if not isinstance(g, dict)]
    assert manifests, got
    assert all(isinstance(g, SnapshotError) for g in refused), refused
    assert len(manifests) + len(refused) == 4
    assert load_snapshot(folder, verify=True).hash == manifests[0]["hash"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["snap"]


@pytest.fixture
def stored_dataset(tmp_path):
    """Dataset v1 in a local blob store, as the dataset job stores it: (store, hash)."""
    from server.storage import LocalBlobStore

    snap = tmp_path / "build" / "v1"
    manifest = write_snapshot(snap, synthetic_episodes(2, steps=6, splits=("train",)), {"task": "push"})
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(snap, arcname="v1")
    store = LocalBlobStore(tmp_path / "store")
    store.put("datasets/v1.tar", buf.getvalue())
    return store, manifest["hash"]


def test_training_jobs_fetching_one_dataset_at_once_share_one_cached_copy(tmp_path, stored_dataset):
    from workers.datasets.job import fetch_snapshot

    store, content_hash = stored_dataset
    cache = tmp_path / "cache"
    others = other_writers_staging(cache / f"v1-{content_hash[:12]}")
    got = run_together(lambda: fetch_snapshot(store, 1, content_hash, cache))
    assert all(isinstance(g, Path) for g in got), got
    assert len(set(got)) == 1
    assert load_snapshot(got[0], verify=True).hash == content_hash
    assert all((f / "half-written.bin").exists() for f in others)
    assert {p.name for p in cache.iterdir()} == {got[0].name, *(f.name for f in others)}


def test_episodes_fetching_one_policy_url_at_once_unpack_it_once_each_whole(tmp_path):
    from robot.policy_store import fetch

    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        for name, size in (("weights.pt", 200_000), ("config.json", 10)):
            info = tarfile.TarInfo(f"push/{name}")
            info.size = size
            t.addfile(info, io.BytesIO(b"\1" * size))
    blob = buf.getvalue()
    digest = hashlib.sha256(blob).hexdigest()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Length", str(len(blob)))
            self.end_headers()
            for i in range(0, len(blob), 4096):  # in pieces, so the downloads overlap
                self.wfile.write(blob[i : i + 4096])

        def log_message(self, *a):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    cache = tmp_path / "cache"
    others = other_writers_staging(cache / digest)
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/push.tar.gz"
        got = run_together(lambda: fetch(url, digest, cache))
    finally:
        server.shutdown()
    assert all(isinstance(g, Path) for g in got), got
    assert set(got) == {cache / digest / "push"}
    assert (cache / digest / "push" / "weights.pt").stat().st_size == 200_000
    assert all((f / "half-written.bin").exists() for f in others)
    assert {p.name for p in cache.iterdir()} == {digest, *(f.name for f in others)}  # no downloads left
