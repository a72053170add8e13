import io

import pytest

from server.storage import BlobExists, BlobNotFound, LocalBlobStore, StorageError, derived_key, original_key


@pytest.fixture
def store(tmp_path):
    return LocalBlobStore(tmp_path / "blobs")


def test_put_open_list_and_checksum(store):
    import hashlib

    data = b"x" * 3_000_000
    digest = store.put("demos/1/derived/frames/0001.jpg", io.BytesIO(data))
    assert digest == hashlib.sha256(data).hexdigest()
    assert store.read_bytes("demos/1/derived/frames/0001.jpg") == data
    assert store.size("demos/1/derived/frames/0001.jpg") == len(data)
    store.put("demos/1/derived/frames/0002.jpg", b"y")
    store.put("demos/2/derived/a.txt", b"z")
    assert list(store.list("demos/1")) == ["demos/1/derived/frames/0001.jpg", "demos/1/derived/frames/0002.jpg"]
    # no temporary files left behind by the atomic writes
    assert not [p for p in (store.root / "demos/1/derived/frames").iterdir() if p.name.startswith(".tmp-")]


def test_derived_blobs_can_be_replaced(store):
    store.put("demos/1/derived/report.json", b"v1")
    store.put("demos/1/derived/report.json", b"v2")
    assert store.read_bytes("demos/1/derived/report.json") == b"v2"


def test_originals_are_immutable(store):
    key = original_key(7, "Clip.MP4")
    assert key == "demos/7/original/video.mp4"
    store.put(key, b"original bytes", immutable=True)
    with pytest.raises(BlobExists):
        store.put(key, b"tampered", immutable=True)
    with pytest.raises(BlobExists):
        store.put(key, b"tampered")  # not even as a plain write
    with pytest.raises(StorageError):
        store.delete(key)
    assert store.read_bytes(key) == b"original bytes"
    assert list(store.list("demos/7")) == [key]


def test_adopt_moves_a_finished_upload_in(store, tmp_path):
    src = tmp_path / "upload.part"
    src.write_bytes(b"video")
    key = original_key(3, "a.mov")
    store.adopt(key, src, immutable=True)
    assert not src.exists() and store.read_bytes(key) == b"video"
    other = tmp_path / "again.part"
    other.write_bytes(b"other")
    with pytest.raises(BlobExists):
        store.adopt(key, other, immutable=True)
    assert other.exists(), "a refused adopt must leave its source alone"


@pytest.mark.parametrize("key", ["", "/abs", "a/../b", "a//b", "./a"])
def test_bad_keys_are_refused(store, key):
    with pytest.raises(StorageError):
        store.put(key, b"x")


def test_missing_blob(store):
    with pytest.raises(BlobNotFound):
        store.open("demos/1/nothing")
    assert not store.exists("demos/1/nothing")
    assert derived_key(1, "a", "b.txt") == "demos/1/derived/a/b.txt"


def test_check_fails_on_unwritable_root(tmp_path):
    store = LocalBlobStore(tmp_path / "blobs")
    store.check()
    (tmp_path / "blobs").rename(tmp_path / "gone")
    (tmp_path / "blobs").write_text("a file where the directory was")
    with pytest.raises(OSError):
        store.check()
