"""Jobs through a real Celery worker over Redis, and the health report."""

import random

from server.health import health
from server.settings import Settings, get_settings
from tests.helpers import wait_for


def run_selftest(client, headers, params, until=("succeeded", "failed")):
    r = client.post("/api/jobs", json={"kind": "selftest", "params": params}, headers=headers)
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    assert r.json()["status"] == "queued" and r.json()["queue"] == "cpu"

    def done():
        body = client.get(f"/api/jobs/{job_id}", headers=headers).json()
        return body if body["status"] in until else None

    return wait_for(done, timeout=60, what=f"job {job_id}")


def test_selftest_round_trip(client, people, celery_worker):
    admin = people["admin"].headers
    n = random.randint(1000, 100000)
    job = run_selftest(client, admin, {"n": n, "steps": 5})
    assert job["status"] == "succeeded", job
    assert job["result"]["sum_of_squares"] == sum(k * k for k in range(n))
    assert job["progress"] == 1.0 and job["message"] == "step 5/5"
    assert job["launched_by_id"] == people["admin"].id
    messages = [line["message"] for line in job["logs"]]
    assert messages[0].startswith("started on") and messages[-1] == "succeeded"
    listed = client.get("/api/jobs?kind=selftest&status=succeeded", headers=admin).json()
    assert [j["id"] for j in listed["items"]] == [job["id"]]


def test_a_failing_job_records_why(client, people, celery_worker):
    job = run_selftest(client, people["admin"].headers, {"n": 10, "fail": True})
    assert job["status"] == "failed"
    assert job["error"] == "ValueError: self-test asked to fail"
    assert any(line["level"] == "error" and "ValueError" in line["message"] for line in job["logs"])


def test_cancel_stops_a_running_job(client, people, celery_worker):
    admin = people["admin"].headers
    job = run_selftest(client, admin, {"n": 10, "steps": 200, "sleep_s": 0.05}, until=("running",))
    r = client.post(f"/api/jobs/{job['id']}/cancel", headers=admin)
    assert r.status_code == 200 and r.json()["status"] == "cancelled"

    def stopped():
        body = client.get(f"/api/jobs/{job['id']}", headers=admin).json()
        return body if any("stopped: cancelled" in line["message"] for line in body["logs"]) else None

    body = wait_for(stopped, timeout=30, what="the worker to notice the cancellation")
    assert body["status"] == "cancelled" and body["progress"] < 1.0 and body["result"] == {}
    assert client.post(f"/api/jobs/{job['id']}/cancel", headers=admin).status_code == 409


def test_health_is_green_with_a_live_worker(client, celery_worker):
    r = client.get("/api/health")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == "ok"
    assert body["database"]["detail"] == "postgresql" and body["broker"]["detail"] == "redis"
    assert any(set(w["queues"]) == {"cpu", "gpu"} for w in body["live_workers"])


def test_health_reports_each_part_that_is_down(db, tmp_path):
    base = get_settings()
    (tmp_path / "not-a-dir").write_text("x")
    broken = Settings(
        data_dir=tmp_path,
        database_url=base.database_url,
        broker_url="redis://127.0.0.1:1/0",
        storage_dir=tmp_path / "not-a-dir",
        worker_stale_seconds=0.000001,
    )
    report = health(db, broken)
    assert report.status == "degraded"
    assert report.database.ok
    assert not report.broker.ok and "Connection refused" in report.broker.detail
    assert not report.storage.ok
    assert not report.workers.ok and report.workers.detail == "no live worker"


def test_health_endpoint_is_503_when_a_part_is_down(client, tmp_path):
    from server.settings import get_settings as dependency

    down = Settings(data_dir=tmp_path, database_url=get_settings().database_url, broker_url="redis://127.0.0.1:1/0")
    client.app.dependency_overrides[dependency] = lambda: down
    r = client.get("/api/health")
    assert r.status_code == 503
    assert r.json()["status"] == "degraded" and r.json()["broker"]["ok"] is False
    assert r.json()["database"]["ok"] is True


def test_metrics_count_requests(client, people):
    client.get("/api/auth/me", headers=people["demonstrator"].headers)
    text = client.get("/metrics").text
    assert 'demoat_http_requests_total{method="GET",route="/api/auth/me",status="200"}' in text
    assert "demoat_demos" in text and "demoat_http_request_seconds_bucket" in text
