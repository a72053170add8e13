"""Device calibration through the API with a real Celery worker: a synthetic video of the printed
board calibrates a device; videos without the board, or with it in too few frames, are refused with
422 and the device keeps its calibration; the device's demos are then reconstructed with it."""

import re

import httpx
import numpy as np
import pytest

from server.models import DeviceCalibration
from sim.tool import Intrinsics
from tests.charuco_video import background, board_video, write_video
from tests.helpers import wait_for

# The simulator's camera at 640×480: its demos (320×240) are then reconstructed with a calibration
# that is right for them, scaled to their size.
SIM_K = Intrinsics.for_size(640, 480)
K = np.array([[SIM_K.fx, 0, SIM_K.cx], [0, SIM_K.fy, SIM_K.cy], [0, 0, 1]])


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibration-videos")
    return {
        "board": board_video(root / "board.mp4", K, np.zeros(5)),
        "desk": write_video(root / "desk.mp4", [background((640, 480))] * 45),
        "brief": board_video(root / "brief.mp4", K, np.zeros(5), frames=60, board_frames={10, 30, 50}),
    }


def add_device(url, admin, name="grabber-1", demonstrator=None, episode=None):
    data = {"name": name, "width": "320", "height": "240"}
    if demonstrator:
        data["demonstrator"] = demonstrator
    files = {"mask": ("mask.png", (episode / "tool_mask.png").read_bytes(), "image/png")} if episode else None
    r = httpx.post(f"{url}/api/devices", headers=admin.headers, data=data, files=files)
    assert r.status_code == 201, r.text
    return r.json()


def calibrate(url, person, device_id, video, wait=180):
    with open(video, "rb") as f:
        return httpx.post(
            f"{url}/api/devices/{device_id}/calibrations",
            params={"wait": wait},
            headers=person.headers,
            files={"file": (video.name, f, "video/mp4")},
            timeout=wait + 60,
        )


def device(url, person, device_id):
    return next(d for d in httpx.get(f"{url}/api/devices", headers=person.headers).json() if d["id"] == device_id)


@pytest.mark.slow
def test_calibrate_then_refusals_keep_it_and_demos_use_it(live_server, people, videos, sim_videos, celery_worker):
    admin, owner = people["admin"], people["demonstrator"]
    dev = add_device(live_server, admin, demonstrator=owner.username, episode=sim_videos["push"])
    assert dev["calibration"] is None and dev["demonstrator"] == owner.username

    r = calibrate(live_server, owner, dev["id"], videos["board"])  # the device's own demonstrator may
    assert r.status_code == 201, r.text
    cal = r.json()
    assert cal["status"] == "accepted" and cal["camera_model"] == "OPENCV"
    assert cal["rms_px"] < 0.5 and cal["frames_used"] >= 12 and cal["coverage"] >= 0.5
    assert (cal["width"], cal["height"]) == (640, 480)
    fx, fy, cx, cy = cal["params"][:4]
    assert abs(fx / SIM_K.fx - 1) < 0.01 and abs(fy / SIM_K.fy - 1) < 0.01
    assert abs(cx - SIM_K.cx) < 3 and abs(cy - SIM_K.cy) < 3
    dev = device(live_server, owner, dev["id"])
    assert dev["calibration"]["id"] == cal["id"]
    # at the device's 320×240: halved, pixel centres kept
    assert dev["intrinsics"] == pytest.approx([fx / 2, fy / 2, (cx + 0.5) / 2 - 0.5, (cy + 0.5) / 2 - 0.5])
    assert dev["distortion"] == pytest.approx(cal["params"][4:])
    before = dev

    for video, reason in ((videos["desk"], r"found in 0 of 45"), (videos["brief"], r"found in [0-3] of 60")):
        r = calibrate(live_server, admin, dev["id"], video)
        assert r.status_code == 422, r.text
        assert re.search(f"Calibration refused: the board was {reason} frames examined", r.json()["detail"]), r.text
        after = device(live_server, admin, dev["id"])
        assert (after["intrinsics"], after["distortion"], after["calibration"]["id"]) == (
            before["intrinsics"],
            before["distortion"],
            before["calibration"]["id"],
        )
    attempts = httpx.get(f"{live_server}/api/devices/{dev['id']}/calibrations", headers=admin.headers).json()
    assert [a["status"] for a in attempts] == ["refused", "refused", "accepted"]
    assert all(a["message"] for a in attempts)
    one = httpx.get(f"{live_server}/api/devices/{dev['id']}/calibrations/{attempts[0]['id']}", headers=admin.headers)
    assert one.status_code == 200 and one.json()["status"] == "refused"

    # a demo recorded with the device is reconstructed with its calibration, held fixed
    ep = sim_videos["push"]
    with open(ep / "video.mp4", "rb") as f:
        r = httpx.post(
            f"{live_server}/api/demos",
            headers=owner.headers,
            data={"task": "push", "device": dev["name"]},
            files={"file": ("push.mp4", f, "video/mp4")},
        )
    assert r.status_code == 201, r.text
    demo_id = r.json()["id"]

    def finished():
        d = httpx.get(f"{live_server}/api/demos/{demo_id}", headers=owner.headers).json()
        return d if d["status"] in ("needs_review", "failed") else None

    demo = wait_for(finished, timeout=300, interval=1.0, what="the pipeline")
    assert demo["status"] == "needs_review", demo
    r = httpx.get(f"{live_server}/api/demos/{demo_id}/artifacts/reconstruction.json", headers=owner.headers)
    assert r.status_code == 200, r.text
    camera = r.json()["camera"]  # the camera pycolmap ended with
    assert camera["model"] == "OPENCV" and (camera["width"], camera["height"]) == (320, 240)
    assert camera["params"] == pytest.approx(dev["intrinsics"] + dev["distortion"], abs=1e-4)


def test_who_may_calibrate_and_what_is_not_a_video(live_server, people, db, videos):
    admin, owner, other = people["admin"], people["demonstrator"], people["annotator"]
    dev = add_device(live_server, admin, name="grabber-2", demonstrator=owner.username)
    r = calibrate(live_server, other, dev["id"], videos["desk"], wait=0)
    assert r.status_code == 403 and "demonstrator may calibrate" in r.json()["detail"]
    r = calibrate(live_server, owner, 999999, videos["desk"], wait=0)
    assert r.status_code == 404
    r = httpx.post(
        f"{live_server}/api/devices/{dev['id']}/calibrations",
        headers=owner.headers,
        files={"file": ("board.mp4", b"not a video at all", "video/mp4")},
    )
    assert r.status_code == 422 and "not a video that can be read" in r.json()["detail"]
    assert db.query(DeviceCalibration).count() == 0  # nothing half-stored
    r = httpx.get(f"{live_server}/api/devices/board.png", headers=other.headers)
    assert r.status_code == 200 and r.content.startswith(b"\x89PNG") and "7x5" in r.headers["x-board"]


def test_a_calibration_video_over_the_request_limit_is_taken_as_an_upload(live_server, people, tmp_path):
    """A real board video is tens of megabytes: it must reach the route (here: refused as no video),
    not stop at the 1 MiB limit of ordinary requests."""
    from server.settings import get_settings

    dev = add_device(live_server, people["admin"], name="grabber-big")
    big = tmp_path / "big.mp4"
    big.write_bytes(b"\0" * (get_settings().max_request_bytes + 1))
    r = calibrate(live_server, people["admin"], dev["id"], big, wait=0)
    assert r.status_code == 422 and "not a video" in r.json()["detail"], r.text


def test_the_device_list_costs_the_same_queries_for_one_device_or_many(client, people, db):
    """Each device's demonstrator and calibrations come in one query each, not one per device."""
    from sqlalchemy import event

    from server.db import get_engine
    from server.models import CalibrationStatus, Device

    admin = people["admin"]
    statements: list[str] = []

    def count(_conn, _cursor, statement, *_args):
        statements.append(statement)

    def listed() -> tuple[int, list[dict]]:
        statements.clear()
        event.listen(get_engine(), "before_cursor_execute", count)
        try:
            r = client.get("/api/devices", headers=admin.headers)
        finally:
            event.remove(get_engine(), "before_cursor_execute", count)
        assert r.status_code == 200, r.text
        return len(statements), r.json()

    def add(i: int) -> None:
        dev = Device(name=f"grabber-{i}", width=640, height=480, demonstrator_id=people["demonstrator"].id)
        dev.calibrations.append(
            DeviceCalibration(status=CalibrationStatus.accepted, video_key=f"calibrations/{i}.mp4", message="ok")
        )
        db.add(dev)
        db.commit()

    add(0)
    listed()  # the first request also notes the token's use
    one, devices = listed()
    for i in range(1, 6):
        add(i)
    many, devices = listed()
    assert len(devices) == 6 and many == one, statements
    assert all(d["demonstrator"] == people["demonstrator"].username and d["calibration"] for d in devices)
