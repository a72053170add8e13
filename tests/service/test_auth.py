import subprocess
import sys

from tests.helpers import ROOT


def login(client, person):
    return client.post("/api/auth/login", json={"username": person.username, "password": person.password})


def test_password_login_sets_a_secure_session_cookie(client, people):
    r = login(client, people["annotator"])
    assert r.status_code == 200 and r.json()["role"] == "annotator"
    cookie = r.headers["set-cookie"]
    assert "demoat_session=dat_" in cookie and "HttpOnly" in cookie and "SameSite=lax" in cookie
    assert client.get("/api/auth/me").json()["username"] == "annotator1"


def test_wrong_password_and_unknown_user(client, people):
    p = people["admin"]
    r = client.post("/api/auth/login", json={"username": p.username, "password": "wrong-password"})
    assert r.status_code == 401 and r.json()["detail"] == "Wrong username or password"
    r = client.post("/api/auth/login", json={"username": "nobody", "password": "whatever"})
    assert r.status_code == 401 and r.json()["detail"] == "Wrong username or password"


def test_logout_revokes_the_session(client, people):
    login(client, people["demonstrator"])
    stolen = client.cookies.get("demoat_session")
    r = client.post("/api/auth/logout", headers={"X-DemoAT-CSRF": "1"})
    assert r.status_code == 204
    client.cookies.set("demoat_session", stolen)
    assert client.get("/api/auth/me").status_code == 401


def test_cookie_requests_that_change_state_need_the_csrf_header(client, people):
    login(client, people["admin"])
    r = client.post("/api/auth/tokens", json={"name": "x"})
    assert r.status_code == 403 and "X-DemoAT-CSRF" in r.json()["detail"]
    r = client.post("/api/auth/tokens", json={"name": "x"}, headers={"X-DemoAT-CSRF": "1"})
    assert r.status_code == 201


def test_a_session_cookie_is_not_an_api_token(client, people):
    login(client, people["admin"])
    secret = client.cookies.get("demoat_session")
    client.cookies.clear()
    assert client.get("/api/auth/me", headers={"Authorization": f"Bearer {secret}"}).status_code == 401


def test_api_tokens_create_use_revoke(client, people):
    p = people["demonstrator"]
    r = client.post("/api/auth/tokens", json={"name": "phone"}, headers=p.headers)
    assert r.status_code == 201
    token, token_id = r.json()["token"], r.json()["id"]
    bearer = {"Authorization": f"Bearer {token}"}
    assert client.get("/api/auth/me", headers=bearer).json()["username"] == p.username
    listed = client.get("/api/auth/tokens", headers=p.headers).json()
    assert {t["name"] for t in listed} == {"test", "phone"} and all("token" not in t for t in listed)
    # someone else cannot revoke it
    other = people["annotator"]
    assert client.delete(f"/api/auth/tokens/{token_id}", headers=other.headers).status_code == 404
    assert client.delete(f"/api/auth/tokens/{token_id}", headers=p.headers).status_code == 204
    assert client.get("/api/auth/me", headers=bearer).status_code == 401


def test_malformed_authorization_header(client):
    r = client.get("/api/auth/me", headers={"Authorization": "Basic abc"})
    assert r.status_code == 401 and "Bearer" in r.json()["detail"]


def test_admin_manages_users(client, people):
    admin = people["admin"]
    r = client.post(
        "/api/users", json={"username": "ann2", "role": "annotator", "password": "longenough"}, headers=admin.headers
    )
    assert r.status_code == 201
    uid = r.json()["id"]
    assert (
        client.post("/api/users", json={"username": "ann2", "role": "annotator"}, headers=admin.headers).status_code
        == 409
    )
    r = client.post(
        "/api/users", json={"username": "x", "role": "annotator", "password": "short"}, headers=admin.headers
    )
    assert r.status_code == 422
    r = client.patch(f"/api/users/{uid}", json={"role": "admin"}, headers=admin.headers)
    assert r.json()["role"] == "admin"
    r = client.patch(f"/api/users/{admin.id}", json={"role": "annotator"}, headers=admin.headers)
    assert r.status_code == 409  # cannot lock oneself out
    token = client.post(f"/api/users/{uid}/tokens", json={"name": "ops"}, headers=admin.headers).json()["token"]
    assert client.get("/api/auth/me", headers={"Authorization": f"Bearer {token}"}).json()["username"] == "ann2"
    page = client.get("/api/users?limit=2", headers=admin.headers).json()
    assert page["total"] == 4 and len(page["items"]) == 2


def test_cli_user_create_prints_a_working_token(client, clean_db):
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "user", "create", "--role", "annotator", "cli-ann"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    token = out.stdout.strip().splitlines()[-1]
    r = client.get("/api/auth/me", headers={"Authorization": f"Bearer {token}"})
    assert r.status_code == 200 and r.json() == {**r.json(), "username": "cli-ann", "role": "annotator"}
    again = subprocess.run(
        [sys.executable, "-m", "server.cli", "user", "create", "--role", "annotator", "cli-ann"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode != 0 and "already exists" in again.stderr
