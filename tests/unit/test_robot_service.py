"""The robot controller service, started as its own process on a free loopback port (sim driver)."""

import hashlib
import http.server
import io
import json
import os
import subprocess
import sys
import tarfile
import threading
import time

import av
import httpx
import pytest

from robot.local_service import free_port
from sim.record import EpisodeConfig, record_episode
from tests.helpers import ROOT, untrained_checkpoint, wait_for

TOKEN = "test-token-0123456789"
SEED = 11


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "push"
    assert record_episode(EpisodeConfig(task="push", seed=SEED, width=64, height=48), out).success
    return out


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robot-service")
    cfg = {
        "driver": "sim",
        "token": TOKEN,
        "episodes_dir": str(tmp / "episodes"),
        "policy_cache": str(tmp / "cache"),
        "robot": {"task": "push", "width": 64, "height": 48},
    }
    (tmp / "robot.json").write_text(json.dumps(cfg))
    port = free_port()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("DEMOAT_ROBOT_TOKEN", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "robot.cli", "serve", "--config", str(tmp / "robot.json"), "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    url = f"http://127.0.0.1:{port}"

    def up():
        try:
            return httpx.get(url + "/api/health", timeout=1).status_code == 200
        except httpx.HTTPError:
            assert proc.poll() is None, proc.stdout.read()
            return False

    wait_for(up, timeout=60, what="the robot service")
    client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)
    yield client, tmp
    client.close()
    proc.terminate()
    proc.wait(timeout=20)


def finished(client, run_id, timeout=60):
    return wait_for(
        lambda: (r := client.get(f"/api/episodes/{run_id}").json())["state"] != "running" and r,
        timeout=timeout,
        interval=0.05,
        what=f"episode {run_id}",
    )


CONSTANT = {"kind": "constant", "action": [0, 0, 0.0, 1, 0, 0, 0, 1, 0, 1], "task": "push", "step_m": 0.01}


def test_a_wrong_token_is_refused_and_nothing_moves(service, demo):
    client, _tmp = service
    bad = {"Authorization": "Bearer not-the-token"}
    body = {"policy": {"kind": "replay", "path": str(demo)}, "seed": SEED, "split": "train"}
    for method, route, kw in [
        ("get", "/api/status", {}),
        ("post", "/api/arm", {"json": {}}),
        ("post", "/api/episodes", {"json": body}),
        ("get", "/api/camera.jpg", {}),
    ]:
        r = getattr(httpx, method)(str(client.base_url) + route, headers=bad, **kw)
        assert r.status_code == 401, (route, r.text)
        r = getattr(httpx, method)(str(client.base_url) + route, **kw)  # no token at all
        assert r.status_code == 401
    s = client.get("/api/status").json()
    assert s["armed"] is False and s["busy"] is False and s["episodes"]["total"] == 0 and s["last_episode"] is None


def test_disarmed_refuses_an_episode(service, demo):
    client, _ = service
    client.post("/api/disarm")
    r = client.post("/api/episodes", json={"policy": {"kind": "replay", "path": str(demo)}, "seed": SEED})
    assert r.status_code == 409 and "arm" in r.json()["detail"]


def test_an_episode_over_http_is_recorded_and_counted(service, demo):
    client, tmp = service
    assert client.post("/api/arm", json={"operator": "tester"}).json()["armed"] is True
    r = client.post(
        "/api/episodes",
        json={
            "policy": {"kind": "replay", "path": str(demo)},
            "seed": SEED,
            "split": "train",
            "max_steps": 150,
            "rate_hz": 10,
        },
    )
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    done = finished(client, run_id)
    result = done["result"]
    assert done["state"] == "finished" and result["outcome"] == "success" and result["success"] is True
    assert result["latency"]["inference_s"]["median_ms"] >= 0 and result["achieved_rate_hz"] > 0
    s = client.get("/api/status").json()
    assert s["episodes"] == {"total": 1, "success": 1} and s["last_episode"]["id"] == run_id
    log = client.get(f"/api/episodes/{run_id}/log").json()
    assert len(log["steps"]) == result["steps"] > 10 and all("latency" in st for st in log["steps"])
    video = client.get(f"/api/episodes/{run_id}/video")
    assert video.status_code == 200 and video.headers["content-type"] == "video/mp4"
    with av.open(io.BytesIO(video.content)) as c:
        frames = sum(1 for _ in c.decode(video=0))
    assert frames == result["steps"] + 1  # every observation and the final frame
    traj = client.get(f"/api/episodes/{run_id}/files/trajectory.txt").text.splitlines()
    assert len(traj) == result["steps"] + 1  # a header and one pose per step
    assert (tmp / "episodes" / run_id / "summary.json").exists()
    assert client.get(f"/api/episodes/{run_id}/files/../robot.json").status_code == 404
    assert [e["id"] for e in client.get("/api/episodes").json()] == [run_id]
    jpg = client.get("/api/camera.jpg")
    assert jpg.status_code == 200 and jpg.content[:2] == b"\xff\xd8"


def test_busy_and_mismatched_policies_are_refused(service, demo):
    client, _ = service
    client.post("/api/arm", json={"operator": "tester"})
    r = client.post(
        "/api/episodes", json={"policy": {"kind": "replay", "path": str(demo)}, "seed": SEED, "task": "stack"}
    )
    assert r.status_code == 422 and "task" in r.json()["detail"]
    bad_layout = {**CONSTANT, "action_layout": ["x", "y", "z", "qw", "qx", "qy", "qz", "a", "b", "g"]}
    r = client.post("/api/episodes", json={"policy": bad_layout, "seed": SEED})
    assert r.status_code == 422 and "layout" in r.json()["detail"]
    first = client.post("/api/episodes", json={"policy": CONSTANT, "seed": SEED, "max_steps": 100000})
    assert first.status_code == 202
    r = client.post("/api/episodes", json={"policy": CONSTANT, "seed": SEED})
    assert r.status_code == 409 and "busy" in r.json()["detail"]
    stopped = client.post(f"/api/episodes/{first.json()['id']}/stop").json()
    assert "result" in stopped, stopped
    assert stopped["result"]["outcome"] == "operator_stop"


def test_estop_over_http_stops_an_episode(service):
    client, _ = service
    client.post("/api/arm", json={"operator": "tester"})
    run_id = client.post("/api/episodes", json={"policy": CONSTANT, "seed": SEED, "max_steps": 100000}).json()["id"]
    wait_for(lambda: client.get(f"/api/episodes/{run_id}").json()["step"] > 3, what="a few steps")
    r = httpx.post(str(client.base_url) + "/api/estop", json={"operator": "anyone"})  # no token needed
    assert r.status_code == 200 and r.json()["estopped"] is True
    result = finished(client, run_id)["result"]
    assert result["outcome"] == "estop" and result["estop_latency_s"] < 0.1
    r = client.post("/api/arm", json={"operator": "tester"})
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    assert client.post("/api/reset").json()["safety"] == "disarmed"


def test_a_silent_client_stops_the_robot_and_keeps_the_record(service):
    client, tmp = service
    client.post("/api/arm", json={"operator": "tester"})
    run_id = client.post(
        "/api/episodes", json={"policy": CONSTANT, "seed": SEED, "max_steps": 100000, "client_timeout_s": 1.0}
    ).json()["id"]
    # the lease starts with the first step, not the scene build (seconds on a loaded machine): seen
    # stepping, then silent
    wait_for(lambda: client.get(f"/api/episodes/{run_id}").json()["step"] > 0, timeout=60, what="the first step")
    time.sleep(2.5)  # the main server is gone: nobody polls
    result = finished(client, run_id)["result"]
    assert result["outcome"] == "lost_client" and result["steps"] > 0
    assert (tmp / "episodes" / run_id / "steps.jsonl").read_text().count("\n") == result["steps"]
    s = client.get("/api/status").json()
    assert s["armed"] is False and "lost_client" in s["safety"]


def test_a_policy_from_a_url_is_checked_and_cached(service, demo, tmp_path):
    client, tmp = service
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        t.add(demo / "meta.json", arcname="push/meta.json")
        t.add(demo / "groundtruth.txt", arcname="push/groundtruth.txt")
    blob = buf.getvalue()
    digest = hashlib.sha256(blob).hexdigest()
    hits = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            hits.append(self.path)
            self.send_response(200)
            self.send_header("Content-Length", str(len(blob)))
            self.end_headers()
            self.wfile.write(blob)

        def log_message(self, *a):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/push.tar.gz"
    try:
        client.post("/api/arm", json={"operator": "tester"})
        wrong = client.post(
            "/api/episodes",
            json={"policy": {"kind": "replay", "url": url, "sha256": "0" * 64}, "seed": SEED, "split": "train"},
        )
        assert wrong.status_code == 422 and "sha256" in wrong.json()["detail"]
        for _ in range(2):
            r = client.post(
                "/api/episodes",
                json={
                    "policy": {"kind": "replay", "url": url, "sha256": digest},
                    "seed": SEED,
                    "split": "train",
                    "max_steps": 5,
                },
            )
            assert r.status_code == 202, r.text
            assert finished(client, r.json()["id"])["result"]["outcome"] == "max_steps"
        assert len(hits) == 2  # the wrong hash and the first good request; the second came from the cache
        assert (tmp / "cache" / digest / "push" / "meta.json").exists()
    finally:
        server.shutdown()


def test_an_ensemble_of_checkpoints_over_http(service, tmp_path):
    client, tmp = service
    members = [{"path": str(untrained_checkpoint(tmp_path / f"m{k}", k))} for k in range(2)]
    client.post("/api/arm", json={"operator": "tester"})
    nested = {"kind": "ensemble", "members": [members[0], {"kind": "ensemble", "members": members}]}
    r = client.post("/api/episodes", json={"policy": nested, "seed": SEED, "max_steps": 3})
    assert r.status_code == 422 and "checkpoints" in r.json()["detail"]
    r = client.post(
        "/api/episodes", json={"policy": {"kind": "ensemble", "members": members}, "seed": SEED, "max_steps": 3}
    )
    assert r.status_code == 202, r.text
    done = finished(client, r.json()["id"])
    assert done["result"]["outcome"] == "max_steps" and done["result"]["steps"] == 3
    summary = json.loads(client.get(f"/api/episodes/{r.json()['id']}/files/summary.json").text)
    assert summary["policy"]["kind"] == "ensemble"
    assert summary["policy"]["resolved_paths"] == [m["path"] for m in members]


def test_the_cli_estop_and_status(service):
    client, _ = service
    url = str(client.base_url)
    env = {**os.environ, "DEMOAT_ROBOT_TOKEN": TOKEN}
    run = subprocess.run(
        [sys.executable, "-m", "robot.cli", "estop", "--url", url],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    assert client.get("/api/status").json()["estopped"] is True
    run = subprocess.run(
        [sys.executable, "-m", "robot.cli", "arm", "--url", url, "--operator", "bob"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 1 and "e-stop" in run.stdout  # refused while e-stopped
    run = subprocess.run(
        [sys.executable, "-m", "robot.cli", "reset", "--url", url],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0 and json.loads(run.stdout)["safety"] == "disarmed"
    run = subprocess.run(
        [sys.executable, "-m", "robot.cli", "status", "--url", url, "--token", "wrong"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 1 and "bearer token" in run.stdout
