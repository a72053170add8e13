"""The permission matrix: every API route, without credentials and with each role.

ROUTES must list every route of the app: a new route without an entry here fails the test, so
nobody adds an endpoint without saying who may call it.
"""

import pytest

from server.app import create_app

PUBLIC = "public"
ANY = "demonstrator"  # any logged-in user
ANNOTATOR = "annotator"
ADMIN = "admin"
RANK = {ANY: 0, ANNOTATOR: 1, ADMIN: 2}

# (method, path) -> least role; with a body that passes validation, so auth is what is tested.
ROUTES = {
    ("GET", "/api/health"): (PUBLIC, None),
    ("POST", "/api/auth/login"): (PUBLIC, {"username": "x", "password": "y"}),
    ("POST", "/api/auth/logout"): (ANY, None),
    ("GET", "/api/auth/me"): (ANY, None),
    ("GET", "/api/auth/tokens"): (ANY, None),
    ("POST", "/api/auth/tokens"): (ANY, {"name": "t"}),
    ("DELETE", "/api/auth/tokens/{token_id}"): (ANY, None),
    ("GET", "/api/users"): (ADMIN, None),
    ("POST", "/api/users"): (ADMIN, {"username": "newbie", "role": "demonstrator"}),
    ("GET", "/api/users/{user_id}"): (ADMIN, None),
    ("PATCH", "/api/users/{user_id}"): (ADMIN, {"is_active": True}),
    ("POST", "/api/users/{user_id}/tokens"): (ADMIN, {"name": "t"}),
    ("GET", "/api/users/{user_id}/tokens"): (ADMIN, None),
    ("DELETE", "/api/users/{user_id}/tokens"): (ADMIN, None),
    ("DELETE", "/api/users/{user_id}/tokens/{token_id}"): (ADMIN, None),
    ("GET", "/api/demos"): (ANY, None),
    ("GET", "/api/demos/{demo_id}"): (ANY, None),
    ("GET", "/api/demos/{demo_id}/reviews"): (ANNOTATOR, None),
    ("POST", "/api/demos/{demo_id}/reviews"): (ANNOTATOR, {"verdict": "accept"}),
    ("POST", "/api/demos/{demo_id}/reviews/undo"): (ANNOTATOR, None),
    ("POST", "/api/demos"): (ANY, None),
    ("POST", "/api/demos/{demo_id}/retry"): (ADMIN, None),
    ("GET", "/api/demos/{demo_id}/artifacts/{name}"): (ANY, None),
    ("GET", "/api/demos/{demo_id}/timeline"): (ANY, None),
    ("GET", "/api/demos/{demo_id}/files"): (ADMIN, None),
    ("GET", "/api/demos/{demo_id}/files/{path}"): (ADMIN, None),
    # review queue, statistics, the 3D view
    ("POST", "/api/review/next"): (ANNOTATOR, None),
    ("GET", "/api/review/queue"): (ANNOTATOR, None),
    ("POST", "/api/review/{demo_id}/claim"): (ANNOTATOR, None),
    ("POST", "/api/review/{demo_id}/release"): (ANNOTATOR, None),
    ("GET", "/api/review/reasons"): (ANY, None),
    ("GET", "/api/review/flags"): (ANY, None),
    ("GET", "/api/review/stats"): (ADMIN, None),
    ("GET", "/api/review/audit"): (ADMIN, None),
    ("POST", "/api/demos/{demo_id}/viewer"): (ANNOTATOR, None),
    ("GET", "/api/viewer/{sid}"): (ANNOTATOR, None),
    ("POST", "/api/viewer/{sid}/select"): (ANNOTATOR, {"frame": 0}),
    ("DELETE", "/api/viewer/{sid}"): (ANNOTATOR, None),
    ("GET", "/viewer/{sid}/"): (ANNOTATOR, None),
    ("OPTIONS", "/api/uploads"): (PUBLIC, None),
    ("POST", "/api/uploads"): (ANY, None),
    ("GET", "/api/uploads"): (ANY, None),
    ("GET", "/api/uploads/{upload_id}"): (ANY, None),
    ("HEAD", "/api/uploads/{upload_id}"): (ANY, None),
    ("PATCH", "/api/uploads/{upload_id}"): (ANY, None),
    ("DELETE", "/api/uploads/{upload_id}"): (ANY, None),
    ("GET", "/api/devices"): (ANY, None),
    ("POST", "/api/devices"): (ADMIN, None),
    ("GET", "/api/devices/board.png"): (ANY, None),
    # an admin or the device's demonstrator (another demonstrator gets 403: tests/service/test_calibration.py)
    ("POST", "/api/devices/{device_id}/calibrations"): (ANY, None),
    ("GET", "/api/devices/{device_id}/calibrations"): (ANY, None),
    ("GET", "/api/devices/{device_id}/calibrations/{calibration_id}"): (ANY, None),
    ("GET", "/api/jobs"): (ADMIN, None),
    ("POST", "/api/jobs"): (ADMIN, {"kind": "selftest", "params": {"n": 3}}),
    ("GET", "/api/jobs/{job_id}"): (ADMIN, None),
    ("POST", "/api/jobs/{job_id}/cancel"): (ADMIN, None),
    # finger labels and models
    ("GET", "/api/labels"): (ANNOTATOR, None),
    ("GET", "/api/labels/summary"): (ANNOTATOR, None),
    ("GET", "/api/labels/next"): (ANNOTATOR, None),
    ("GET", "/api/labels/export"): (ANNOTATOR, None),
    ("POST", "/api/labels/import"): (ANNOTATOR, {"images": [], "annotations": []}),
    ("GET", "/api/labels/demos/{demo_id}"): (ANNOTATOR, None),
    ("GET", "/api/labels/demos/{demo_id}/frames/{frame}"): (ANNOTATOR, None),
    ("PUT", "/api/labels/demos/{demo_id}/frames/{frame}"): (
        ANNOTATOR,
        {"tips": [{"u": 1, "v": 1}, {"u": 2, "v": 2}], "gripper": 0},
    ),
    ("DELETE", "/api/labels/demos/{demo_id}/frames/{frame}"): (ANNOTATOR, None),
    ("GET", "/api/finger-models"): (ANNOTATOR, None),
    ("GET", "/api/finger-models/{version}"): (ANNOTATOR, None),
    ("POST", "/api/finger-models/{version}/accept"): (ADMIN, None),
    ("POST", "/api/finger-models/{version}/reject"): (ADMIN, None),
    # datasets and policies
    ("POST", "/api/datasets"): (ADMIN, {"selection": {"task": "push"}}),
    ("GET", "/api/datasets"): (ADMIN, None),
    ("GET", "/api/datasets/{dataset_id}"): (ADMIN, None),
    ("GET", "/api/datasets/{dataset_id}/samples"): (ADMIN, None),
    ("GET", "/api/datasets/{dataset_id}/frames/{episode}/{name}"): (ADMIN, None),
    ("GET", "/api/datasets/{dataset_id}/download"): (ADMIN, None),
    ("GET", "/api/policies"): (ADMIN, None),
    ("GET", "/api/policies/{version}"): (ADMIN, None),
    ("POST", "/api/policies/{version}/accept"): (ADMIN, None),
    ("POST", "/api/policies/{version}/reject"): (ADMIN, None),
    ("GET", "/api/policies/{version}/curves"): (ADMIN, None),
    ("GET", "/api/policies/{version}/predictions"): (ADMIN, None),
    ("GET", "/api/policies/{version}/archive.tar"): (ADMIN, None),
    ("GET", "/api/jobs/{job_id}/curves"): (ADMIN, None),
    ("GET", "/api/jobs/{job_id}/study"): (ADMIN, None),
    # robots and closed-loop episodes
    ("POST", "/api/robots"): (ADMIN, {"name": "r1", "url": "http://127.0.0.1:9", "driver": "sim", "token": "t" * 16}),
    ("GET", "/api/robots"): (ADMIN, None),
    ("GET", "/api/robots/{robot_id}"): (ADMIN, None),
    ("DELETE", "/api/robots/{robot_id}"): (ADMIN, None),
    ("POST", "/api/robots/{robot_id}/arm"): (ADMIN, None),
    ("POST", "/api/robots/{robot_id}/disarm"): (ADMIN, None),
    ("POST", "/api/robots/{robot_id}/estop"): (ADMIN, None),
    ("POST", "/api/robots/{robot_id}/reset"): (ADMIN, None),
    ("GET", "/api/robots/{robot_id}/camera.jpg"): (ADMIN, None),
    ("GET", "/api/evaluations"): (ADMIN, None),
    ("GET", "/api/jobs/{job_id}/episodes"): (ADMIN, None),
    ("GET", "/api/jobs/{job_id}/episodes/lerobot.tar"): (ADMIN, None),
    ("POST", "/api/evaluation-episodes/{episode_id}/mark"): (ADMIN, {"success": True}),
    ("GET", "/api/evaluation-episodes/{episode_id}/files/{name}"): (ADMIN, None),
    ("POST", "/api/evaluation-episodes/{episode_id}/viewer"): (ADMIN, None),
}


def app_routes() -> set[tuple[str, str]]:
    spec = create_app().openapi()
    return {(m.upper(), p) for p, ops in spec["paths"].items() for m in ops}


def test_every_route_is_in_the_matrix():
    assert app_routes() == set(ROUTES), "update ROUTES in tests/test_permissions.py"


def concrete(path: str) -> str:
    return (
        path.replace("{token_id}", "999999")
        .replace("{user_id}", "999999")
        .replace("{demo_id}", "999999")
        .replace("{job_id}", "999999")
        .replace("{upload_id}", "0" * 32)
        .replace("{name}", "trajectory.txt")
        .replace("{path}", "original/video.mp4")
        .replace("{frame}", "0")
        .replace("{version}", "999999")
        .replace("{sid}", "no-such-view")
        .replace("{dataset_id}", "999999")
        .replace("{episode}", "d1")
        .replace("{robot_id}", "999999")
        .replace("{device_id}", "999999")
        .replace("{calibration_id}", "999999")
        .replace("{episode_id}", "999999")
        .replace("{name}", "000000.jpg")
    )


def call(client, method, path, body, headers=None):
    return client.request(method, concrete(path), json=body, headers=headers or {})


@pytest.mark.parametrize("route", sorted(ROUTES), ids=lambda r: f"{r[0]} {r[1]}")
def test_route_permissions(client, people, route):
    method, path = route
    need, body = ROUTES[route]
    if need == PUBLIC:
        r = call(client, method, path, body)
        assert r.status_code != 403 and "Log in or send an API token" not in r.text, r.text
        return
    r = call(client, method, path, body)
    assert r.status_code == 401, f"no credentials: {r.status_code} {r.text}"
    assert method == "HEAD" or "detail" in r.json()
    r = call(client, method, path, body, {"Authorization": "Bearer dat_not-a-real-token"})
    assert r.status_code == 401
    for role, person in people.items():
        r = call(client, method, path, body, person.headers)
        if RANK[role] < RANK[need]:
            assert r.status_code == 403, f"{role}: {r.status_code} {r.text}"
            assert method == "HEAD" or need in r.json()["detail"]
        else:
            assert r.status_code not in (401, 403), f"{role}: {r.status_code} {r.text}"
            assert r.status_code < 500, r.text


def test_deactivated_user_is_locked_out(client, people):
    admin, demo = people["admin"], people["demonstrator"]
    assert client.get("/api/auth/me", headers=demo.headers).status_code == 200
    r = client.patch(f"/api/users/{demo.id}", json={"is_active": False}, headers=admin.headers)
    assert r.status_code == 200
    assert client.get("/api/auth/me", headers=demo.headers).status_code == 401
    r = client.post("/api/auth/login", json={"username": demo.username, "password": demo.password})
    assert r.status_code == 401
