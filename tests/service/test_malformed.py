"""Malformed requests get a clear 4xx in the one error shape, never a 500."""

import pytest


@pytest.fixture
def admin(people):
    return people["admin"].headers


def detail(r):
    body = r.json()
    assert set(body) == {"detail"}, body
    return body["detail"]


def test_bad_json(client, admin):
    r = client.post("/api/jobs", content=b'{"kind": "selftest",', headers={**admin, "content-type": "application/json"})
    assert r.status_code == 422
    assert any(e["type"] == "json_invalid" for e in detail(r))


def test_wrong_types_and_unknown_fields(client, admin):
    r = client.post("/api/jobs", json={"kind": "selftest", "params": [1, 2]}, headers=admin)
    assert r.status_code == 422 and detail(r)[0]["loc"] == ["body", "params"]
    r = client.post("/api/jobs", json={"kind": "no-such-kind"}, headers=admin)
    assert r.status_code == 422
    r = client.post("/api/jobs", json={"kind": "selftest", "extra": 1}, headers=admin)
    assert r.status_code == 422 and detail(r)[0]["type"] == "extra_forbidden"
    r = client.get("/api/demos?limit=abc", headers=admin)
    assert r.status_code == 422 and detail(r)[0]["loc"] == ["query", "limit"]
    r = client.get("/api/demos?limit=100000", headers=admin)
    assert r.status_code == 422


def test_validation_errors_do_not_echo_secrets(client):
    r = client.post("/api/auth/login", json={"username": "", "password": "hunter2-secret"})
    assert r.status_code == 422 and "hunter2-secret" not in r.text


def test_job_kinds_that_are_not_launched_directly(client, admin):
    for kind in ("process_demo", "build_dataset"):  # uploads and POST /api/datasets launch these
        r = client.post("/api/jobs", json={"kind": kind}, headers=admin)
        assert r.status_code == 422 and "cannot be launched" in detail(r), kind


def test_unknown_and_malformed_ids(client, admin):
    for path in ("/api/jobs/424242", "/api/demos/424242", "/api/users/424242"):
        r = client.get(path, headers=admin)
        assert r.status_code == 404 and "424242" in detail(r)
    r = client.get("/api/jobs/not-a-number", headers=admin)
    assert r.status_code == 422
    r = client.post("/api/jobs/424242/cancel", headers=admin)
    assert r.status_code == 404


def test_unknown_path_and_method(client, admin):
    r = client.get("/api/nothing-here", headers=admin)
    assert r.status_code == 404 and "/api/nothing-here" in detail(r)
    r = client.delete("/api/jobs", headers=admin)
    assert r.status_code == 405 and "DELETE" in detail(r)


def test_oversized_body_announced(client, admin):
    big = b"{" + b" " * (2 * 1024 * 1024) + b"}"
    r = client.post("/api/jobs", content=big, headers={**admin, "content-type": "application/json"})
    assert r.status_code == 413 and "limit" in detail(r)


def test_oversized_body_streamed_without_length(client, admin):
    def chunks():
        for _ in range(40):
            yield b" " * 65536

    r = client.post("/api/jobs", content=chunks(), headers={**admin, "content-type": "application/json"})
    assert r.status_code == 413


def test_bad_content_length(client, admin):
    r = client.post(
        "/api/jobs", content=b"{}", headers={**admin, "content-type": "application/json", "content-length": "abc"}
    )
    assert r.status_code == 400
