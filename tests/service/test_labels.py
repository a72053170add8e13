"""Fingertip labels through the API (who and when, COCO out and back in, what to label next), and
the training job on the real worker: a versioned model that the pipeline uses once accepted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.storage import get_blob_store
from tests.helpers import make_demo, truth, wait_for


@pytest.fixture
def two_demos(db, people, sim_videos, tmp_path):
    ids = [
        make_demo(db, people["demonstrator"].id, sim_videos["push"], "kitchen", tmp_path),
        make_demo(db, people["demonstrator"].id, sim_videos["stack"], "garage", tmp_path),
    ]
    return dict(zip(("push", "stack"), ids, strict=True))


def frames_json(client, person, demo_id) -> dict:
    r = client.get(f"/api/demos/{demo_id}/artifacts/frames.json", headers=person.headers)
    assert r.status_code == 200, r.text
    return r.json()


def test_label_crud_records_who_and_when(client, people, two_demos, sim_videos):
    ann, admin = people["annotator"], people["admin"]
    d = two_demos["push"]
    fj = frames_json(client, ann, d)
    url = f"/api/labels/demos/{d}/frames/3"
    body = truth(sim_videos["push"], fj, 3)
    r = client.put(url, json=body, headers=ann.headers)
    assert r.status_code == 201, r.text
    first = r.json()
    assert first["labelled_by"] == ann.username and first["source"] == "human"
    assert first["tips"][0]["u"] == pytest.approx(body["tips"][0]["u"]) and first["gripper"] == body["gripper"]
    assert client.get(url, headers=ann.headers).json()["id"] == first["id"]

    body["tips"][1] = {"u": 10.0, "v": 12.0, "visibility": "occluded"}
    r = client.put(url, json=body, headers=admin.headers)
    assert r.status_code == 200, r.text
    second = r.json()
    assert second["id"] == first["id"] and second["labelled_by"] == admin.username
    assert second["tips"][1] == {"u": 10.0, "v": 12.0, "visibility": "occluded"}
    assert second["created_at"] == first["created_at"] and second["updated_at"] > first["updated_at"]

    listed = client.get("/api/labels", params={"demo_id": d}, headers=ann.headers).json()
    assert listed["total"] == 1 and listed["items"][0]["frame"] == 3
    page = client.get(f"/api/labels/demos/{d}", headers=ann.headers).json()
    assert page["width"] == 320 and page["height"] == 240 and len(page["frames"]) == len(fj["frames"])
    assert page["frames"][3]["label"]["id"] == first["id"] and page["frames"][2]["label"] is None
    s = client.get("/api/labels/summary", headers=ann.headers).json()
    assert s["total"] == 1 and s["goal"] == 155 and s["remaining"] == 154 and s["by_labeller"] == {admin.username: 1}

    # bad input says what is wrong
    n = len(fj["frames"])
    r = client.put(f"/api/labels/demos/{d}/frames/{n}", json=body, headers=ann.headers)
    assert r.status_code == 422 and f"frames 0–{n - 1}" in r.json()["detail"]
    outside = {"tips": [{"u": 400, "v": 10}, {"u": 5, "v": 5}], "gripper": 0}
    r = client.put(url, json=outside, headers=ann.headers)
    assert r.status_code == 422 and "outside the 320×240 frame" in r.json()["detail"]
    outside["tips"][0]["visibility"] = "out_of_frame"
    assert client.put(url, json=outside, headers=ann.headers).status_code == 200
    assert client.put(url, json={"tips": [{"u": 1, "v": 1}], "gripper": 0}, headers=ann.headers).status_code == 422
    assert client.put(url, json={**body, "gripper": 2}, headers=ann.headers).status_code == 422
    assert client.put("/api/labels/demos/999/frames/0", json=body, headers=ann.headers).status_code == 404

    assert client.delete(url, headers=ann.headers).status_code == 204
    assert client.get(url, headers=ann.headers).status_code == 404
    assert client.delete(url, headers=ann.headers).status_code == 404


def test_demonstrators_cannot_label(client, people, two_demos, sim_videos):
    demo = people["demonstrator"]
    d = two_demos["push"]
    body = truth(sim_videos["push"], frames_json(client, demo, d), 0)  # their own demo: they may see it
    r = client.put(f"/api/labels/demos/{d}/frames/0", json=body, headers=demo.headers)
    assert r.status_code == 403 and "annotator" in r.json()["detail"]
    for path in ("/api/labels", "/api/labels/next", "/api/labels/export", f"/api/labels/demos/{d}"):
        assert client.get(path, headers=demo.headers).status_code == 403, path
    assert client.post("/api/labels/import", content=b"{}", headers=demo.headers).status_code == 403
    assert (
        client.put(f"/api/labels/demos/{d}/frames/0", json=body, headers=people["annotator"].headers).status_code == 201
    )


def test_coco_export_import_round_trip(client, people, two_demos, sim_videos):
    ann, admin = people["annotator"], people["admin"]
    for kind, who, frames in (("push", ann, (0, 5, 9)), ("stack", admin, (2, 7, 20, 40))):
        d = two_demos[kind]
        fj = frames_json(client, ann, d)
        for i in frames:
            body = truth(sim_videos[kind], fj, i)
            if i == 7:
                body["tips"][0]["visibility"] = "occluded"
                body["gripper"] = None
            assert client.put(f"/api/labels/demos/{d}/frames/{i}", json=body, headers=who.headers).status_code == 201

    r = client.get("/api/labels/export", headers=ann.headers)
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    exported = r.json()
    assert exported["categories"][0]["keypoints"] == ["left_tip", "right_tip"]
    assert len(exported["images"]) == len(exported["annotations"]) == 7
    im, a = exported["images"][0], exported["annotations"][0]
    assert im["file_name"].startswith(f"demos/{two_demos['push']}/frames/full/") and im["width"] == 320
    assert a["attributes"]["labeller"] == ann.username and a["attributes"]["labelled_at"].endswith("Z")
    assert {x["attributes"]["gripper"] for x in exported["annotations"]} == {0, 1, None}
    assert 1 in [x["keypoints"][2] for x in exported["annotations"]]  # the occluded tip

    for lab in client.get("/api/labels", headers=ann.headers).json()["items"]:
        assert (
            client.delete(f"/api/labels/demos/{lab['demo_id']}/frames/{lab['frame']}", headers=ann.headers).status_code
            == 204
        )
    r = client.post("/api/labels/import", content=json.dumps(exported), headers=admin.headers)
    assert r.status_code == 200, r.text
    assert r.json() == {"created": 7, "updated": 0, "skipped": 0}
    again = client.get("/api/labels/export", headers=ann.headers).json()
    strip = lambda doc: {k: v for k, v in doc.items() if k != "info"}  # noqa: E731
    for x in again["annotations"]:
        assert x["attributes"].pop("source") == "import"
    for x in exported["annotations"]:
        x["attributes"].pop("source")
    assert strip(again) == strip(exported)  # who, when, where, visibility and gripper survive
    assert client.post("/api/labels/import", content=json.dumps(exported), headers=admin.headers).json() == {
        "created": 0,
        "updated": 0,
        "skipped": 7,
    }
    assert client.post(
        "/api/labels/import", params={"replace": "true"}, content=json.dumps(exported), headers=admin.headers
    ).json() == {"created": 0, "updated": 7, "skipped": 0}

    # a file another tool wrote: frames named by file name only, in another pixel size (240×240)
    other = {
        "images": [{"id": 1, "file_name": im["file_name"], "width": 240, "height": 240}],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "keypoints": [119.5, 59.5, 2, 0, 0, 0],
                "attributes": {"gripper": 1},
            }
        ],
    }
    r = client.post("/api/labels/import", params={"replace": "true"}, content=json.dumps(other), headers=ann.headers)
    assert r.json() == {"created": 0, "updated": 1, "skipped": 0}
    lab = client.get(f"/api/labels/demos/{two_demos['push']}/frames/0", headers=ann.headers).json()
    assert lab["tips"][0] == {"u": pytest.approx(159.5), "v": pytest.approx(59.5), "visibility": "visible"}
    assert lab["tips"][1]["visibility"] == "out_of_frame" and lab["labelled_by"] == ann.username

    bad = json.loads(json.dumps(exported))
    bad["images"][0]["demo_id"] = 999
    r = client.post("/api/labels/import", content=json.dumps(bad), headers=ann.headers)
    assert r.status_code == 422 and "no demo 999" in r.json()["detail"]
    bad = json.loads(json.dumps(exported))
    bad["annotations"][1]["keypoints"] = [1, 2, 2]
    r = client.post("/api/labels/import", content=json.dumps(bad), headers=ann.headers)
    assert r.status_code == 422 and "keypoints must be 6 numbers" in r.json()["detail"]
    r = client.post("/api/labels/import", content=b"not json", headers=ann.headers)
    assert r.status_code == 422 and "not JSON" in r.json()["detail"]
    assert client.get("/api/labels/summary", headers=ann.headers).json()["total"] == 7


def test_next_frames_spread_over_demos_and_skip_labelled(client, people, two_demos, sim_videos):
    ann = people["annotator"]
    r = client.get("/api/labels/next", params={"limit": 6}, headers=ann.headers)
    assert r.status_code == 200, r.text
    nxt = r.json()
    assert nxt["model_version"] is None
    picks = [(i["demo_id"], i["frame"]) for i in nxt["items"]]
    assert len(set(picks)) == 6 and {d for d, _ in picks} == set(two_demos.values())
    assert {i["scene"] for i in nxt["items"]} == {"kitchen", "garage"}
    for d in two_demos.values():  # spread in time: no two picks of a demo are neighbours
        fr = sorted(f for dd, f in picks if dd == d)
        assert all(b - a > 3 for a, b in zip(fr, fr[1:], strict=False)), fr
    first = nxt["items"][0]
    fj = frames_json(client, ann, first["demo_id"])
    kind = next(k for k, v in two_demos.items() if v == first["demo_id"])
    client.put(
        f"/api/labels/demos/{first['demo_id']}/frames/{first['frame']}",
        json=truth(sim_videos[kind], fj, first["frame"]),
        headers=ann.headers,
    )
    again = client.get(
        "/api/labels/next", params={"limit": 6, "skip": [f"{d}:{f}" for d, f in picks[1:3]]}, headers=ann.headers
    ).json()
    got = {(i["demo_id"], i["frame"]) for i in again["items"]}
    assert (first["demo_id"], first["frame"]) not in got and not got & set(picks[1:3])
    assert client.get("/api/labels/next", params={"skip": "x"}, headers=ann.headers).status_code == 422


@pytest.mark.slow
def test_training_job_makes_a_versioned_model_the_pipeline_uses_once_accepted(
    client, people, two_demos, sim_videos, celery_worker, db
):
    from server.models import DemoStage, StageStatus
    from workers.celery_app import app as celery_app
    from workers.fingers.job import model_for_pipeline

    ann, admin = people["annotator"], people["admin"]
    r = client.post("/api/jobs", json={"kind": "train_fingers", "params": {"steps": 20}}, headers=admin.headers)
    assert r.status_code == 422 and "at least 8 labelled frames" in r.json()["detail"]
    labelled = 0
    for kind, d in two_demos.items():
        fj = frames_json(client, ann, d)
        for i in range(0, len(fj["frames"]), 4):
            client.put(f"/api/labels/demos/{d}/frames/{i}", json=truth(sim_videos[kind], fj, i), headers=ann.headers)
            labelled += 1
    r = client.post(
        "/api/jobs", json={"kind": "train_fingers", "params": {"steps": 20, "lr": 1}}, headers=admin.headers
    )
    assert r.status_code == 422 and "Unknown train_fingers params: lr" in r.json()["detail"]

    def train() -> dict:
        r = client.post(
            "/api/jobs", json={"kind": "train_fingers", "params": {"steps": 15, "batch": 8}}, headers=admin.headers
        )
        assert r.status_code == 201, r.text
        assert r.json()["queue"] == "gpu"
        job_id = r.json()["id"]

        def done():
            j = client.get(f"/api/jobs/{job_id}", headers=admin.headers).json()
            return j if j["status"] in ("succeeded", "failed") else None

        job = wait_for(done, timeout=300, interval=1, what="the training job")
        assert job["status"] == "succeeded", (job["error"], [x["message"] for x in job["logs"]][-3:])
        assert any("step 15/15" in x["message"] or "held out" in x["message"] for x in job["logs"])
        return job

    job = train()
    assert job["result"]["version"] == 1 and job["result"]["n_labels"] == labelled
    models = client.get("/api/finger-models", headers=ann.headers).json()
    assert [(m["version"], m["status"], m["in_use"]) for m in models] == [(1, "trained", False)]
    m = models[0]
    assert m["job_id"] == job["id"] and m["n_labels"] == labelled
    assert m["metrics"]["held_out"]["frames"] > 0
    assert m["metrics"]["train"]["frames"] + m["metrics"]["held_out"]["frames"] == labelled
    # the metrics are the stored model's: PCK@5 recomputed from its stored predictions on every
    # labelled frame lies between its training and held-out PCK (errors in small-frame pixels)
    preds = json.loads(get_blob_store().read_bytes("finger-models/v1/predictions.json"))["demos"]
    hits = []
    for kind, d in two_demos.items():
        fj = frames_json(client, ann, d)
        video = client.get(f"/api/demos/{d}", headers=ann.headers).json()["video"]
        sx, sy = 240 / video["width"], 240 / video["height"]
        for i in range(0, len(fj["frames"]), 4):
            for tip, (pu, pv) in zip(truth(sim_videos[kind], fj, i)["tips"], preds[str(d)][i]["tips"], strict=True):
                if tip["visibility"] == "visible":
                    hits.append(np.hypot((pu - tip["u"]) * sx, (pv - tip["v"]) * sy) < 5.0)
    pcks = (m["metrics"]["train"]["pck5"], m["metrics"]["held_out"]["pck5"])
    assert min(pcks) - 0.03 <= float(np.mean(hits)) <= max(pcks) + 0.03, (np.mean(hits), pcks)
    assert model_for_pipeline()[0] is None  # trained is not accepted: no detector for the pipeline yet
    assert client.get("/api/labels/next", headers=ann.headers).json()["model_version"] is None

    assert client.post("/api/finger-models/1/accept", headers=ann.headers).status_code == 403
    r = client.post("/api/finger-models/1/accept", headers=admin.headers)
    assert r.status_code == 200 and r.json()["in_use"] and r.json()["accepted_by"] == admin.username
    assert client.post("/api/finger-models/1/accept", headers=admin.headers).status_code == 409
    # model-assisted labelling: the least confident unlabelled frames first, prediction filled in
    nxt = client.get("/api/labels/next", params={"limit": 5}, headers=ann.headers).json()
    assert nxt["model_version"] == 1 and len(nxt["items"]) == 5
    confs = [i["prediction"]["confidence"] for i in nxt["items"]]
    assert confs == sorted(confs) and all(i["prediction"]["model_version"] == 1 for i in nxt["items"])
    assert len(nxt["items"][0]["prediction"]["tips"]) == 2

    d = two_demos["stack"]

    def fingers_stage_source() -> str:
        db.expire_all()
        st = db.query(DemoStage).filter_by(demo_id=d, name="fingers").one()
        st.status = StageStatus.pending
        db.commit()
        # the fingers stage on the worker, as the pipeline's chain sends it
        assert celery_app.send_task("demoat.stage", args=[d, "fingers"], queue="cpu").get(timeout=180) == "done"
        r = client.get(f"/api/demos/{d}/artifacts/gripper.json", headers=ann.headers)
        grip = r.json()
        assert len(grip["frames"]) == len(frames_json(client, ann, d)["frames"])
        return grip["source"]

    assert fingers_stage_source() == "finger model v1"
    # demos processed after a model was trained are pre-filled from their fingers stage instead
    from server.labels import pipeline_predictions
    from server.models import Demo

    db.expire_all()
    from_stage = pipeline_predictions(get_blob_store(), db.get(Demo, d))
    from_model = client.get(f"/api/labels/demos/{d}", headers=ann.headers).json()["frames"]
    assert len(from_stage) == len(from_model) and from_stage[5]["version"] == 1
    left = from_model[5]["prediction"]["tips"][0]  # the same detector on the same frame, either way
    assert from_stage[5]["tips"][0] == pytest.approx([left["u"], left["v"]], abs=0.05)
    assert train()["result"]["version"] == 2
    assert fingers_stage_source() == "finger model v1"  # v2 is only trained
    client.post("/api/finger-models/2/accept", headers=admin.headers)
    assert fingers_stage_source() == "finger model v2"
    r = client.post("/api/finger-models/2/reject", headers=admin.headers)
    assert r.status_code == 200 and r.json()["status"] == "rejected" and not r.json()["in_use"]
    assert [m["in_use"] for m in client.get("/api/finger-models", headers=ann.headers).json()] == [False, True]
    assert fingers_stage_source() == "finger model v1"
    assert client.get("/api/finger-models/9", headers=ann.headers).status_code == 404
