"""Uploading videos: tus (with a real tus client), multipart, de-duplication, bad inputs."""

import hashlib
import socket
import time
from urllib.parse import urlparse

import httpx
import pytest
from tusclient import client as tus

from server.models import Demo, DemoStatus
from server.settings import get_settings
from server.storage import get_blob_store
from tests.helpers import make_video


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def originals():
    """Stored originals (a worker may be adding derived files of other demos meanwhile)."""
    store = get_blob_store()
    return {k: hashlib.sha256(store.read_bytes(k)).hexdigest() for k in store.list("demos") if "/original/" in k}


def test_tus_upload_resumes_after_a_cut_connection(live_server, people, sim_videos, db):
    video = sim_videos["push"] / "video.mp4"
    data = video.read_bytes()
    person = people["demonstrator"]
    c = tus.TusClient(f"{live_server}/api/uploads", headers=person.headers)
    up = c.uploader(
        str(video),
        chunk_size=64 * 1024,
        metadata={
            "filename": "clip.mp4",
            "filetype": "video/mp4",
            "task": "push",
            "scene": "kitchen",
            "objects": "red cube, mug",
        },
    )
    up.upload_chunk()
    up.upload_chunk()
    url = up.url
    # cut the connection in the middle of the next PATCH body
    offset = 2 * 64 * 1024
    u = urlparse(url)
    sent = 20_000
    with socket.create_connection((u.hostname, u.port)) as s:
        head = (
            f"PATCH {u.path} HTTP/1.1\r\nHost: {u.netloc}\r\nTus-Resumable: 1.0.0\r\n"
            f"Authorization: Bearer {person.token}\r\nContent-Type: application/offset+octet-stream\r\n"
            f"Upload-Offset: {offset}\r\nContent-Length: {64 * 1024}\r\n\r\n"
        ).encode()
        s.sendall(head + data[offset : offset + sent])
        time.sleep(0.5)  # the bytes travel, then the connection drops (phone goes into a tunnel)

    def offset_now():
        r = httpx.head(url, headers={**person.headers, "Tus-Resumable": "1.0.0"})
        return int(r.headers["Upload-Offset"]) if int(r.headers["Upload-Offset"]) > offset else None

    from tests.helpers import wait_for

    kept = wait_for(offset_now, timeout=10, what="the server to keep the partial chunk")
    assert kept == offset + sent  # what arrived before the cut is kept
    # a fresh client (think: the page after a reload) resumes from the server's offset
    resumed = tus.TusClient(f"{live_server}/api/uploads", headers=person.headers).uploader(
        str(video), url=url, chunk_size=256 * 1024, upload_checksum=True
    )
    assert resumed.offset == kept
    resumed.upload()
    head = httpx.head(url, headers={**person.headers, "Tus-Resumable": "1.0.0"})
    demo_id = int(head.headers["X-Demo-Id"])
    demo = db.get(Demo, demo_id)
    assert demo.sha256 == sha(video) and demo.size_bytes == len(data)
    assert demo.task.value == "push" and demo.scene == "kitchen" and demo.objects == ["red cube", "mug"]
    stored = get_blob_store().read_bytes(demo.original_key)
    assert stored == data  # byte-identical
    assert demo.video["codec"] == "h264" and demo.video["width"] == 320
    assert [s.name for s in demo.stages] == ["probe", "frames", "reconstruct", "fingers", "actions", "quality"]

    # the same bytes again, through tus: the existing demo
    again = tus.TusClient(f"{live_server}/api/uploads", headers=person.headers).uploader(
        str(video), chunk_size=1 << 20, metadata={"task": "push", "filename": "again.mp4"}
    )
    again.upload()
    head2 = httpx.head(again.url, headers={**person.headers, "Tus-Resumable": "1.0.0"})
    assert int(head2.headers["X-Demo-Id"]) == demo_id
    assert db.query(Demo).count() == 1


def test_tus_protocol_details(live_server, people):
    h = {**people["demonstrator"].headers, "Tus-Resumable": "1.0.0"}
    r = httpx.options(f"{live_server}/api/uploads")
    assert (
        r.status_code == 204 and "creation" in r.headers["Tus-Extension"] and "checksum" in r.headers["Tus-Extension"]
    )
    assert httpx.post(f"{live_server}/api/uploads", headers={"Tus-Resumable": "1.0.0"}).status_code == 401
    r = httpx.post(f"{live_server}/api/uploads", headers={**h, "Upload-Length": "100"})
    assert r.status_code == 400 and "task" in r.json()["detail"]
    meta = "task " + __import__("base64").b64encode(b"push").decode()
    assert (
        httpx.post(
            f"{live_server}/api/uploads", headers={**h, "Upload-Length": "0", "Upload-Metadata": meta}
        ).status_code
        == 422
    )
    big = str(get_settings().max_upload_bytes + 1)
    assert (
        httpx.post(
            f"{live_server}/api/uploads", headers={**h, "Upload-Length": big, "Upload-Metadata": meta}
        ).status_code
        == 413
    )
    assert (
        httpx.post(
            f"{live_server}/api/uploads",
            headers={**people["demonstrator"].headers, "Upload-Length": "10", "Upload-Metadata": meta},
        ).status_code
        == 412
    )
    r = httpx.post(f"{live_server}/api/uploads", headers={**h, "Upload-Length": "10", "Upload-Metadata": meta})
    assert r.status_code == 201
    url = live_server + r.headers["Location"]
    octets = {**h, "Content-Type": "application/offset+octet-stream"}
    assert httpx.patch(url, headers={**octets, "Upload-Offset": "3"}, content=b"abc").status_code == 409
    assert httpx.patch(url, headers={**h, "Upload-Offset": "0"}, content=b"abc").status_code == 415
    bad_sum = {**octets, "Upload-Offset": "0", "Upload-Checksum": "sha1 " + "A" * 28}
    assert httpx.patch(url, headers=bad_sum, content=b"abc").status_code == 460
    assert httpx.head(url, headers=h).headers["Upload-Offset"] == "0"  # the bad chunk was discarded
    assert httpx.patch(url, headers={**octets, "Upload-Offset": "0"}, content=b"x" * 11).status_code == 413
    # another user cannot see or touch it
    other = {**people["annotator"].headers, "Tus-Resumable": "1.0.0"}
    assert httpx.head(url, headers=other).status_code == 404
    assert httpx.delete(url, headers=h).status_code == 204
    assert httpx.head(url, headers=h).status_code == 410


BAD = {
    "not_a_video": "not a video we can read",
    "corrupt": "not a video we can read",
    "empty": "The file is empty",
    "too_short": "too short",
    "unsupported_codec": "Unsupported video codec",
}


def bad_file(kind, tmp_path, good):
    p = tmp_path / f"{kind}.mp4"
    if kind == "not_a_video":
        p.write_text("these are my holiday notes, not a video\n" * 50)
    elif kind == "corrupt":
        p.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "too_short":
        make_video(p, seconds=1.0)
    elif kind == "unsupported_codec":
        p = make_video(tmp_path / "png.mov", seconds=2.5, codec="png", fmt="mov")
    return p


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_videos_are_rejected_clearly_and_nothing_else_changes(kind, client, people, sim_videos, tmp_path, db):
    person = people["demonstrator"]
    good = sim_videos["stack"] / "video.mp4"
    r = client.post(
        "/api/demos",
        headers=person.headers,
        data={"task": "stack"},
        files={"file": ("good.mp4", good.read_bytes(), "video/mp4")},
    )
    assert r.status_code == 201, r.text
    before, good_demo = originals(), r.json()
    path = bad_file(kind, tmp_path, good)
    r = client.post(
        "/api/demos",
        headers=person.headers,
        data={"task": "push"},
        files={"file": (path.name, path.read_bytes(), "video/mp4")},
    )
    assert r.status_code == 422 and BAD[kind] in r.json()["detail"], r.text
    assert originals() == before
    assert client.get(f"/api/demos/{good_demo['id']}", headers=person.headers).json()["sha256"] == good_demo["sha256"]
    rejected = db.query(Demo).filter(Demo.status == DemoStatus.rejected).all()
    if kind != "empty":
        assert len(rejected) == 1 and BAD[kind] in rejected[0].failure_reason  # the attempt is on record
        assert not list(get_blob_store().list(f"demos/{rejected[0].id}"))
    assert not list(get_settings().upload_dir.glob("multipart-*"))


def test_too_long_videos_are_rejected(client, people, tmp_path):
    from server.settings import Settings
    from server.settings import get_settings as dependency

    strict = Settings(**{**get_settings().model_dump(), "max_video_seconds": 2.0})
    client.app.dependency_overrides[dependency] = lambda: strict
    p = make_video(tmp_path / "long.mp4", seconds=3.0)
    r = client.post(
        "/api/demos",
        headers=people["demonstrator"].headers,
        data={"task": "push"},
        files={"file": ("long.mp4", p.read_bytes(), "video/mp4")},
    )
    assert r.status_code == 422 and "too long" in r.json()["detail"]


def test_multipart_duplicates_and_bad_fields(client, people, sim_videos):
    p = people["demonstrator"]
    video = (sim_videos["push"] / "video.mp4").read_bytes()
    r1 = client.post(
        "/api/demos",
        headers=p.headers,
        data={"task": "push", "objects": "cube"},
        files={"file": ("a.mp4", video, "video/mp4")},
    )
    r2 = client.post(
        "/api/demos", headers=p.headers, data={"task": "push"}, files={"file": ("b.mp4", video, "video/mp4")}
    )
    assert r1.status_code == 201 and r2.status_code == 200 and r1.json()["id"] == r2.json()["id"]
    r = client.post("/api/demos", headers=p.headers, data={"task": "juggle"}, files={"file": ("a.mp4", video)})
    assert r.status_code == 422
    r = client.post("/api/demos", headers=p.headers, data={"task": "push"})
    assert r.status_code == 422
    r = client.post(
        "/api/demos",
        headers=p.headers,
        data={"task": "push", "device": "nope"},
        files={"file": ("c.mp4", video + b"x")},
    )
    assert r.status_code == 422 and "Unknown device" in r.json()["detail"]


def test_the_api_and_the_workers_agree_on_the_stages():
    from server.uploads import PIPELINE_STAGES
    from workers.pipeline.stages import OUTPUTS, STAGES

    assert PIPELINE_STAGES == tuple(STAGES) == tuple(OUTPUTS)
