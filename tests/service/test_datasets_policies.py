"""Datasets and policies through the API with the real worker: accepted demos frozen into a
snapshot (splits by held-out scene, counts, samples, download that matches its hash), a
training job on it (progress, live curves), the versioned policy with offline metrics, accept, and
its checkpoint archive fetched through a signed link as a robot controller would; bad input refused
with a message that says what to change."""

from __future__ import annotations

import hashlib
import io
import json
import tarfile

import numpy as np
import pytest

from tests.helpers import accept_demo, wait_job


@pytest.mark.slow
def test_a_dataset_is_frozen_trained_on_and_its_policy_fetched_by_a_signed_link(
    client, people, processed_demo, celery_worker, tmp_path, live_server
):
    from policy.snapshot import load_snapshot
    from server.db import session_scope
    from server.models import Policy
    from server.registry import archive_url
    from server.settings import get_settings

    admin, ann = people["admin"], people["annotator"]
    ids = [accept_demo(client, processed_demo, ann, s) for s in ("kitchen", "kitchen", "garage")]
    processed_demo(flags=[], scene="kitchen")  # waiting for review: never in a dataset
    # bad selections are refused before anything is built
    for body, words in [
        ({"selection": {"task": "push", "scenes": ["nowhere"]}}, "No accepted demo matches"),
        ({"selection": {"task": "stack"}}, "No accepted demo matches"),
        ({"selection": {"task": "push"}, "splits": {"test_scenes": ["moon"]}}, "test split would be empty"),
        ({"selection": {"task": "push"}, "splits": {"test_scenes": ["kitchen", "garage"]}}, "training split"),
        ({"selection": {"task": "push", "colour": "red"}}, "unknown selection fields: colour"),
        ({"selection": {"task": "push"}, "splits": {"val_fraction": 1.5}}, "val_fraction must be"),
    ]:
        r = client.post("/api/datasets", headers=admin.headers, json=body)
        assert r.status_code == 422 and words in r.json()["detail"], (body, r.text)
    body = {
        "name": "push kitchen",
        "selection": {"task": "push"},
        "splits": {"test_scenes": ["garage"], "val_fraction": 0.0, "missing_gripper": "open"},
    }
    r = client.post("/api/datasets", headers=admin.headers, json=body)
    assert r.status_code == 201, r.text
    ds = r.json()
    assert ds["version"] == 1 and ds["status"] == "building" and ds["job_id"]
    assert wait_job(client, admin, ds["job_id"])["status"] == "succeeded"
    ds = client.get(f"/api/datasets/{ds['id']}", headers=admin.headers).json()
    assert ds["status"] == "ready" and ds["counts"]["episodes"] == 3
    assert {k: v["episodes"] for k, v in ds["counts"]["by_split"].items()} == {"test": 1, "train": 2}
    assert ds["counts"]["by_scene"]["garage"]["episodes"] == 1 and "can" in ds["counts"]["by_object"]
    samples = client.get(f"/api/datasets/{ds['id']}/samples", params={"n": 3}, headers=admin.headers).json()
    assert len(samples["samples"]) == 3 and all(len(s["action"]) == 10 for s in samples["samples"])
    img = client.get(samples["samples"][0]["image"], headers=admin.headers)
    assert img.status_code == 200 and img.content[:2] == b"\xff\xd8"
    # the download is the snapshot whose hash the dataset names
    tar = client.get(f"/api/datasets/{ds['id']}/download", headers=admin.headers)
    assert tar.status_code == 200
    with tarfile.open(fileobj=io.BytesIO(tar.content)) as t:
        t.extractall(tmp_path, filter="data")
    snap = load_snapshot(tmp_path / "v1", verify=True)
    assert snap.hash == ds["content_hash"] and sorted(e.demo_id for e in snap.select("train")) == ids[:2]

    # training: bad parameters refused, then a real (tiny) run
    for params, words in [
        ({"dataset_id": ds["id"], "augmentations": ["sepia"]}, "unknown augmentation 'sepia'"),
        ({"dataset_id": ds["id"], "model": "gpt"}, "unknown model 'gpt'"),
        ({"dataset_id": ds["id"], "ema": 1.5}, "ema must be 0 (off) or a decay"),
        ({"dataset_id": 999}, "No dataset 999"),
        ({}, "needs dataset_id"),
    ]:
        r = client.post("/api/jobs", headers=admin.headers, json={"kind": "train_policy", "params": params})
        assert r.status_code == 422 and words in r.json()["detail"], (params, r.text)
    params = {
        "dataset_id": ds["id"],
        "model": "paper",
        "steps": 8,
        "batch_size": 4,
        "checkpoint_every": 4,
        "eval_every": 4,
        "augmentations": ["crop", "jitter"],
    }
    r = client.post("/api/jobs", headers=admin.headers, json={"kind": "train_policy", "params": params})
    assert r.status_code == 201 and r.json()["queue"] == "gpu", r.text
    job = wait_job(client, admin, r.json()["id"], timeout=600)
    assert job["status"] == "succeeded", (job["error"], [x["message"] for x in job["logs"]][-5:])
    assert job["result"]["version"] == 1
    curves = client.get(f"/api/jobs/{job['id']}/curves", headers=admin.headers).json()
    assert [s for s, _ in curves["train"]] == list(range(1, 9))
    policies = client.get("/api/policies", headers=admin.headers).json()
    assert [(p["version"], p["status"], p["in_use"]) for p in policies] == [(1, "trained", False)]
    p = policies[0]
    m = p["metrics"]
    assert m["split"] == "test" and m["episodes"] == 1 and m["bc_mse"]["value"] > 0
    assert m["random"]["bc_mse"]["value"] > 0 and p["dataset_id"] == ds["id"] and p["task"] == "push"
    assert client.get("/api/policies/1/curves", headers=admin.headers).json()["train"]
    pred = client.get("/api/policies/1/predictions", headers=admin.headers).json()
    assert len(pred["predicted"]) == len(pred["recorded"]) == len(pred["frames"]) > 0
    r = client.post("/api/policies/1/accept", headers=admin.headers)
    assert r.status_code == 200 and r.json()["in_use"]
    assert client.post("/api/policies/1/accept", headers=admin.headers).status_code == 409

    # a robot controller fetches the archive by a signed link, without a login
    with session_scope() as db:
        url = archive_url(get_settings(), db.query(Policy).filter_by(version=1).one())
    path = url.split("://", 1)[1].split("/", 1)[1]
    got = client.get(f"/{path}")
    assert got.status_code == 200 and hashlib.sha256(got.content).hexdigest() == p["archive_sha256"]
    tampered = path[:-1] + ("0" if path[-1] != "0" else "1")  # another signature (never the same by chance)
    assert client.get(f"/{tampered}").status_code == 403
    assert client.get("/api/policies/1/archive.tar").status_code == 401
    with tarfile.open(fileobj=io.BytesIO(got.content)) as t:
        names = t.getnames()
    assert "policy-v1/config.json" in names and "policy-v1/model.safetensors" in names
    assert not any("/training/" in n for n in names)  # the run's resumable state stays out

    # a study: a grid of tiny runs, the augmentation heatmap and the data-fraction curve
    grid = {
        "dataset_id": ds["id"],
        "grid": [[], ["flip"], ["crop", "flip"]],
        "fractions": [0.01, 1.0],
        "steps": 3,
        "batch_size": 4,
    }
    r = client.post(
        "/api/jobs", headers=admin.headers, json={"kind": "policy_study", "params": {**grid, "grid": [["sepia"]]}}
    )
    assert r.status_code == 422 and "sepia" in r.json()["detail"]
    r = client.post("/api/jobs", headers=admin.headers, json={"kind": "policy_study", "params": grid})
    assert r.status_code == 201, r.text
    study = wait_job(client, admin, r.json()["id"], timeout=600)
    assert study["status"] == "succeeded", (study["error"], [x["message"] for x in study["logs"]][-3:])
    res = study["result"]
    assert res["runs"] == 6 and res["none_bc_mse"] > 0
    assert len(res["skipped"]) == 3 and all(n.endswith("@0.01#0") for n in res["skipped"])  # 1 % of 2 episodes
    names = res["augmentations"]
    flip, crop = names.index("flip"), names.index("crop")
    assert (
        res["heatmap_bc_mse"][flip][flip] > 0 and res["heatmap_bc_mse"][crop][flip] == res["heatmap_bc_mse"][flip][crop]
    )
    assert res["heatmap_bc_mse"][crop][crop] is None  # crop alone was not in the grid
    assert set(res["fraction_curve_bc_mse"]["flip"]) == {"1"}
    runs = client.get(f"/api/jobs/{study['id']}/study", headers=admin.headers).json()["runs"]
    assert sorted(r["name"] for r in runs) == sorted([r["name"] for r in res["results"]] + res["skipped"])

    # deployment: the policy runs closed loop on a simulated robot through its controller service
    for k, ep in enumerate(deploy(client, admin, tmp_path, live_server, ds["id"])):
        assert ep["index"] == k and ep["task"] == "push" and ep["split"] == "heldout" and ep["steps"] > 0


def deploy(client, admin, tmp_path, registry_url: str, dataset_id: int) -> list[dict]:
    from core.evaluation import seed_list
    from server.settings import get_settings
    from server.storage import get_blob_store
    from tests.helpers import robot_service

    token = "robot-token-for-the-suite"
    service = robot_service(tmp_path / "robot", token)
    url = next(service)
    try:
        body = {"name": "sim-1", "url": url, "driver": "sim", "token": token}
        assert (
            client.post("/api/robots", headers=admin.headers, json={**body, "token": "wrong-token"}).status_code == 422
        )  # the controller refuses the token: not registered
        assert client.post("/api/robots", headers=admin.headers, json={**body, "driver": "xarm7"}).status_code == 422
        r = client.post("/api/robots", headers=admin.headers, json=body)
        assert r.status_code == 201 and r.json()["online"], r.text
        robot = r.json()
        params = {
            "policy_version": 1,
            "robot_id": robot["id"],
            "episodes": 2,
            "split": "heldout",
            "max_steps": 4,
            "step_length_m": 0.01,
            "min_step_norm": 1.0,  # every step lengthened to a whole unit: 1 cm
            "registry_url": registry_url,
        }
        r = client.post("/api/jobs", headers=admin.headers, json={"kind": "deploy_policy", "params": params})
        assert r.status_code == 409 and "disarmed" in r.json()["detail"], r.text  # nobody armed it
        r = client.post(
            "/api/jobs", headers=admin.headers, json={"kind": "deploy_policy", "params": {**params, "episodes": 0}}
        )
        assert r.status_code == 422 and "episodes must be" in r.json()["detail"]
        r = client.post(
            "/api/jobs", headers=admin.headers, json={"kind": "deploy_policy", "params": {**params, "min_step_norm": 2}}
        )
        assert r.status_code == 422 and "min_step_norm must be" in r.json()["detail"]
        assert client.post(f"/api/robots/{robot['id']}/arm", headers=admin.headers).json()["status"]["armed"]
        r = client.post("/api/jobs", headers=admin.headers, json={"kind": "deploy_policy", "params": params})
        assert r.status_code == 201, r.text
        job = wait_job(client, admin, r.json()["id"], timeout=300)
        assert job["status"] == "succeeded", (job["error"], [x["message"] for x in job["logs"]][-5:])
        assert job["result"]["episodes"] == 2 and len(job["result"]["ci95"]) == 2
        eps = client.get(f"/api/jobs/{job['id']}/episodes", headers=admin.headers).json()
        assert [e["seed"] for e in eps["items"]] == seed_list("heldout", 2)  # the split's fixed list
        assert all(e["outcome"] in ("success", "max_steps") for e in eps["items"]), [
            (e["outcome"], e["summary"]) for e in eps["items"]
        ]
        store = get_blob_store(get_settings().storage_dir)
        first = eps["items"][0]
        video = client.get(f"/api/evaluation-episodes/{first['id']}/files/video.mp4", headers=admin.headers)
        assert video.status_code == 200 and len(video.content) > 1000
        steps = client.get(f"/api/evaluation-episodes/{first['id']}/files/steps.jsonl", headers=admin.headers).text
        assert len(steps.strip().splitlines()) == first["steps"]
        moves = [np.linalg.norm(json.loads(line)["action"][:3]) for line in steps.strip().splitlines()]
        assert min(moves) >= 0.01 - 1e-9, moves  # the least step reached the controller
        assert store.exists(f"evaluations/job{job['id']}/0001/summary.json")
        # the episodes in the LeRobot layout, next.success where an episode succeeded
        tar = client.get(f"/api/jobs/{job['id']}/episodes/lerobot.tar", headers=admin.headers)
        assert tar.status_code == 200
        with tarfile.open(fileobj=io.BytesIO(tar.content)) as t:
            t.extractall(tmp_path / "eval-export", filter="data")
        from workers.datasets.lerobot import read_lerobot

        exported = read_lerobot(tmp_path / "eval-export" / f"evaluation-job{job['id']}")
        assert exported["info"]["total_episodes"] == 2 and "next.success" in exported["info"]["features"]
        assert exported["info"]["total_frames"] == sum(e["steps"] for e in eps["items"])
        # an operator's verdict changes the rate
        for e in eps["items"]:
            r = client.post(
                f"/api/evaluation-episodes/{e['id']}/mark",
                headers=admin.headers,
                json={"success": e["index"] == 0, "note": "" if e["index"] == 0 else "missed the object"},
            )
            assert r.status_code == 200
        again = client.get(f"/api/jobs/{job['id']}/episodes", headers=admin.headers).json()
        assert again["successes"] == 1 and again["judged"] == 2 and 0 < again["ci95"][0] < 0.5 < again["ci95"][1]
        ensemble_deployment(client, admin, params, dataset_id, store)
        # the big button
        stopped = client.post(f"/api/robots/{robot['id']}/estop", headers=admin.headers).json()
        assert stopped["status"]["estopped"] and not stopped["status"]["armed"]
        cam = client.get(f"/api/robots/{robot['id']}/camera.jpg", headers=admin.headers)
        assert cam.status_code == 200 and cam.content[:2] == b"\xff\xd8"
        return eps["items"]
    finally:
        service.close()


def ensemble_deployment(client, admin, params: dict, dataset_id: int, store) -> None:
    """A second training of the dataset, its policy the moving average of its weights (``ema``),
    deployed with v1 as one policy (policy.ensemble); bad ensembles refused before anything runs."""
    train = {"dataset_id": dataset_id, "model": "paper", "steps": 2, "batch_size": 4, "seed": 1, "eval_every": 2}
    r = client.post("/api/jobs", headers=admin.headers, json={"kind": "train_policy", "params": {**train, "ema": 0.5}})
    assert r.status_code == 201, r.text
    job = wait_job(client, admin, r.json()["id"], timeout=600)
    assert job["status"] == "succeeded" and job["result"]["version"] == 2, job["error"]
    v2 = next(p for p in client.get("/api/policies", headers=admin.headers).json() if p["version"] == 2)
    averaged, last = v2["metrics"]["bc_mse"]["value"], v2["metrics"]["last_step_weights"]["bc_mse"]["value"]
    assert averaged > 0 and last > 0 and averaged != last  # the average of steps 1 and 2 is not step 2's weights
    for others, words in (([1], "other policy versions"), ([99], "no policy version 99"), ("2", "list of policy")):
        r = client.post(
            "/api/jobs",
            headers=admin.headers,
            json={"kind": "deploy_policy", "params": {**params, "ensemble_with": others}},
        )
        assert r.status_code == 422 and words in r.json()["detail"], (others, r.text)
    for crops in (3, "5", True):
        deploy = {"kind": "deploy_policy", "params": {**params, "test_crops": crops}}
        r = client.post("/api/jobs", headers=admin.headers, json=deploy)
        assert r.status_code == 422 and "test_crops must be one of" in r.json()["detail"], (crops, r.text)
    r = client.post(
        "/api/jobs",
        headers=admin.headers,
        json={"kind": "deploy_policy", "params": {**params, "episodes": 1, "ensemble_with": [2], "test_crops": 5}},
    )
    assert r.status_code == 201, r.text
    job = wait_job(client, admin, r.json()["id"], timeout=300)
    assert job["status"] == "succeeded", (job["error"], [x["message"] for x in job["logs"]][-5:])
    assert any("policy v1 + v2 on sim-1" in x["message"] for x in job["logs"])
    summary = json.loads(store.read_bytes(f"evaluations/job{job['id']}/0000/summary.json"))
    assert summary["policy"]["kind"] == "ensemble" and len(summary["policy"]["resolved_paths"]) == 2
    assert summary["policy"]["test_crops"] == 5  # the robot acted on the mean over five crops
    results = client.get("/api/evaluations?task=push", headers=admin.headers).json()["items"]
    assert [(r["ensemble_with"], r["test_crops"]) for r in results if r["job_id"] == job["id"]] == [([2], 5)]
