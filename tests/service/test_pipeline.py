"""The pipeline end to end with a real worker and Redis: a simulated episode uploaded through
tus reaches needs_review with an accurate trajectory; failed stages keep their inputs and are
retried; a worker killed mid-stage has its stage redelivered and finished without duplicates."""

import json
import os
import signal
import subprocess

import httpx
import numpy as np
import pytest
from tusclient import client as tus

from core.trajectory import ate_rmse, path_length, read_tum
from server.models import Demo, DemoStage
from server.storage import get_blob_store
from tests.helpers import wait_for


def register_device(client_or_url, admin, episode):
    files = {"mask": ("mask.png", (episode / "tool_mask.png").read_bytes(), "image/png")}
    data = {"name": "sim-grabber", "width": "320", "height": "240"}
    r = httpx.post(f"{client_or_url}/api/devices", headers=admin.headers, data=data, files=files)
    assert r.status_code == 201, r.text
    return r.json()


def wait_status(url, person, demo_id, statuses, timeout=300):
    def check():
        d = httpx.get(f"{url}/api/demos/{demo_id}", headers=person.headers).json()
        return d if d["status"] in statuses else None

    return wait_for(check, timeout=timeout, interval=1.0, what=f"demo {demo_id} to reach {statuses}")


@pytest.mark.slow
def test_tus_upload_to_needs_review_with_an_accurate_trajectory(live_server, people, sim_videos, celery_worker):
    ep = sim_videos["push"]
    admin, person = people["admin"], people["demonstrator"]
    register_device(live_server, admin, ep)
    up = tus.TusClient(f"{live_server}/api/uploads", headers=person.headers).uploader(
        str(ep / "video.mp4"),
        chunk_size=100_000,
        metadata={"task": "push", "device": "sim-grabber", "filename": "push.mp4"},
    )
    up.upload()
    demo_id = int(httpx.head(up.url, headers={**person.headers, "Tus-Resumable": "1.0.0"}).headers["X-Demo-Id"])
    running: dict[str, list[float]] = {}  # the progress seen of each stage while it ran

    def progressing():
        d = httpx.get(f"{live_server}/api/demos/{demo_id}", headers=person.headers).json()
        for s in d["stages"]:
            if s["status"] == "running":
                running.setdefault(s["name"], []).append(s["progress"])
        return d if d["status"] in ("needs_review", "failed") else None

    demo = wait_for(progressing, timeout=300, interval=0.25, what="the pipeline")
    assert demo["status"] == "needs_review", demo
    stages = {s["name"]: s for s in demo["stages"]}
    assert all(stages[n]["status"] == "done" for n in ("probe", "frames", "reconstruct", "actions", "quality"))
    assert stages["fingers"]["status"] == "skipped"
    # the long stage reported its progress while it ran, and it only grew
    seen = running.get("reconstruct", [])
    assert any(0.0 < f < 1.0 for f in seen), running
    assert seen == sorted(seen)
    assert all(s["progress"] == 1.0 for s in demo["stages"])
    # a clean recording passes the quality stage without a flag
    assert demo["quality"]["flags"] == [] and demo["flag_count"] == 0, demo["quality"]["flags"]
    assert demo["scale"] > 0 and demo["quality"]["metrics"]["registered_ratio"] >= 0.98
    # the trajectory matches the simulator's ground truth
    text = httpx.get(f"{live_server}/api/demos/{demo_id}/artifacts/trajectory.txt", headers=person.headers).text
    (ep.parent / "est.txt").write_text(text)
    est, gt = read_tum(ep.parent / "est.txt"), read_tum(ep / "groundtruth.txt")
    idx = [int(round(s * 30)) for s in est.stamps]
    ate, _ = ate_rmse(est.c, gt.c[idx])
    assert ate <= 0.01 * path_length(gt.c[idx])
    actions = httpx.get(f"{live_server}/api/demos/{demo_id}/artifacts/actions.csv", headers=person.headers).text
    assert len(actions.strip().splitlines()) - 1 == len(est) - demo["quality"]["metrics"]["segments"]
    frame = httpx.get(f"{live_server}/api/demos/{demo_id}/artifacts/frames/small/000000.jpg", headers=person.headers)
    assert frame.status_code == 200 and frame.content[:2] == b"\xff\xd8"
    for bad in ("frames/full/%2E%2E/%2E%2E/secret.jpg", "sfm/database.db", "frames/full/000000.png"):
        assert (
            httpx.get(f"{live_server}/api/demos/{demo_id}/artifacts/{bad}", headers=person.headers).status_code == 404
        )


@pytest.mark.slow
def test_a_failed_stage_keeps_its_inputs_and_can_be_retried(client, people, celery_worker, tmp_path, db):
    person, admin = people["demonstrator"], people["admin"]
    blank = tmp_path / "blank.mp4"
    from fractions import Fraction

    import av

    with av.open(str(blank), "w") as c:  # a grey wall: nothing to reconstruct
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 96, 64, "yuv420p"
        s.codec_context.time_base = Fraction(1, 30)
        for i in range(90):
            f = av.VideoFrame.from_ndarray(np.full((64, 96, 3), 128, np.uint8), format="rgb24")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    r = client.post(
        "/api/demos",
        headers=person.headers,
        data={"task": "stack"},
        files={"file": ("blank.mp4", blank.read_bytes(), "video/mp4")},
    )
    assert r.status_code == 201, r.text
    demo_id = r.json()["id"]

    def failed():
        d = client.get(f"/api/demos/{demo_id}", headers=person.headers).json()
        return d if d["status"] == "failed" else None

    d = wait_for(failed, timeout=180, interval=0.5, what="the pipeline to fail")
    assert d["failed_stage"] == "reconstruct" and "fewer than two frames" in d["failure_reason"]
    stages = {s["name"]: s for s in d["stages"]}
    assert stages["frames"]["status"] == "done" and stages[d["failed_stage"]]["status"] == "failed"
    store = get_blob_store()
    original = db.get(Demo, demo_id).original_key
    assert store.read_bytes(original) == blank.read_bytes()  # the input is kept, unchanged
    frames_before = sorted(store.list(f"demos/{demo_id}/derived/frames"))
    assert frames_before
    assert client.post(f"/api/demos/{demo_id}/retry", headers=person.headers).status_code == 403
    r = client.post(f"/api/demos/{demo_id}/retry", headers=admin.headers)
    assert r.status_code == 200 and r.json()["status"] == "processing"
    d = wait_for(failed, timeout=180, interval=0.5, what="the retried stage")
    stages = {s["name"]: s for s in d["stages"]}
    assert stages[d["failed_stage"]]["attempts"] == 2 and stages["frames"]["attempts"] == 1
    assert sorted(store.list(f"demos/{demo_id}/derived/frames")) == frames_before
    assert client.post(f"/api/demos/{demo_id}/retry", headers=admin.headers).status_code == 200


def pool_children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


@pytest.mark.slow
def test_a_worker_killed_mid_stage_has_it_redelivered(client, people, sim_videos, celery_worker, db):
    person = people["demonstrator"]
    video = (sim_videos["stack"] / "video.mp4").read_bytes()
    r = client.post(
        "/api/demos", headers=person.headers, data={"task": "stack"}, files={"file": ("stack.mp4", video, "video/mp4")}
    )
    demo_id = r.json()["id"]

    def reconstructing():
        db.expire_all()
        s = db.query(DemoStage).filter_by(demo_id=demo_id, name="reconstruct").one()
        return s if s.status.value == "running" else None

    wait_for(reconstructing, timeout=120, interval=0.1, what="the reconstruct stage to start")
    children = pool_children(celery_worker.pid)
    assert children, "the prefork worker has a pool process"
    for pid in children:
        os.kill(pid, signal.SIGKILL)  # the machine running the stage dies
    d = wait_for(
        lambda: (
            (x := client.get(f"/api/demos/{demo_id}", headers=person.headers).json())["status"]
            in ("needs_review", "failed")
            and x
        ),
        timeout=300,
        interval=1.0,
        what="the redelivered stage",
    )
    assert d["status"] == "needs_review", d
    stages = {s["name"]: s for s in d["stages"]}
    assert stages["reconstruct"]["attempts"] == 2 and stages["frames"]["attempts"] == 1
    # the killed stage's work was done again, whole: a reconstruction of every sampled frame
    store = get_blob_store()
    frames = json.loads(store.read_bytes(f"demos/{demo_id}/derived/frames.json"))["frames"]
    rec = json.loads(store.read_bytes(f"demos/{demo_id}/derived/reconstruction.json"))
    assert rec["names"] == [f["name"] for f in frames]
    assert len(rec["poses"]) >= 0.95 * len(frames)
    assert stages["reconstruct"]["status"] == "done" and stages["actions"]["status"] == "done"
    trajectory = store.read_bytes(f"demos/{demo_id}/derived/trajectory.txt").decode().strip().splitlines()
    assert len(trajectory) == len(rec["poses"])
    # and nothing was stored twice
    stored = list(store.list(f"demos/{demo_id}/derived/frames/full"))
    assert len(stored) == len(frames) == len(set(stored))
