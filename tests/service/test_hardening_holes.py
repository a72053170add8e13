"""Issue 11, leaks and holes: nobody sees another's demo, no open redirect, throttled logins, quotas,
malformed input answered 4xx, owner-only files, security headers."""

from __future__ import annotations

import base64
import os
import stat
import subprocess
import sys
from datetime import timedelta

import httpx
import pytest

from tests.helpers import ROOT, make_video

TUS = {"Tus-Resumable": "1.0.0"}
OCTETS = {**TUS, "Content-Type": "application/offset+octet-stream"}


def b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


def detail(r) -> str:
    body = r.json()
    assert set(body) == {"detail"}, body
    return body["detail"]


def post_video(client, person, data: bytes, **form):
    return client.post(
        "/api/demos",
        headers=person.headers,
        data={"task": "push", **form},
        files={"file": ("v.mp4", data, "video/mp4")},
    )


# --- 6: de-duplication is per owner; a rejected attempt blocks nothing --------------------------


def test_identical_bytes_from_another_user_are_their_own_demo(client, people, sim_videos):
    a, b = people["demonstrator"], people["annotator"]
    data = (sim_videos["push"] / "video.mp4").read_bytes()
    ra = post_video(client, a, data, notes="A's private note", scene="A's kitchen")
    assert ra.status_code == 201
    rb = post_video(client, b, data, scene="B's lab")
    assert rb.status_code == 201, rb.text  # a new demo, not A's
    body = rb.json()
    assert body["id"] != ra.json()["id"] and body["owner_id"] == b.id
    assert "A's" not in rb.text
    assert client.get(f"/api/demos/{body['id']}", headers=b.headers).status_code == 200
    # the same owner again: still the same demo (200)
    again = post_video(client, a, data)
    assert again.status_code == 200 and again.json()["id"] == ra.json()["id"]


def test_identical_bytes_through_tus_from_another_user(live_server, people, sim_videos):
    data = (sim_videos["stack"] / "video.mp4").read_bytes()
    ids = []
    for who in ("demonstrator", "annotator"):
        h = {**people[who].headers, **OCTETS, "Upload-Length": str(len(data)), "Upload-Metadata": f"task {b64('push')}"}
        r = httpx.post(f"{live_server}/api/uploads", headers=h, content=data, timeout=30)
        assert r.status_code == 201, r.text
        ids.append(int(r.headers["X-Demo-Id"]))
    assert ids[0] != ids[1]
    r = httpx.get(f"{live_server}/api/demos/{ids[1]}", headers=people["annotator"].headers)
    assert r.json()["owner_id"] == people["annotator"].id


def test_a_rejected_file_can_be_uploaded_again(client, people, tmp_path):
    from server.settings import get_settings

    person = people["demonstrator"]
    data = make_video(tmp_path / "short.mp4", seconds=1.5).read_bytes()
    r1 = post_video(client, person, data)
    assert r1.status_code == 422 and "too short" in detail(r1)
    settings = get_settings()
    old = settings.min_video_seconds
    settings.min_video_seconds = 1.0  # the rules changed (or the device is registered now)
    try:
        r2 = post_video(client, person, data)
    finally:
        settings.min_video_seconds = old
    assert r2.status_code == 201, r2.text
    assert r2.json()["status"] in ("processing", "needs_review")
    listed = client.get("/api/demos", headers=person.headers).json()
    assert listed["total"] == 2  # the rejected attempt stays on record


# --- 7: no open redirect after login ------------------------------------------------------------


@pytest.mark.parametrize(
    "target", ["//evil.example/phish", "/\\evil.example/phish", "/\t/evil.example/", "https://evil.example/"]
)
def test_login_never_sends_the_browser_off_site(target, browser, live_server, people):
    from urllib.parse import quote

    context = browser.new_context()
    context.route(
        "**/*",
        lambda route: (
            route.continue_() if route.request.url.startswith(live_server) else route.fulfill(status=200, body="EVIL")
        ),
    )
    page = context.new_page()
    try:
        page.goto(f"{live_server}/?next={quote(target, safe='')}")
        person = people["demonstrator"]
        page.fill("input[name=username]", person.username)
        page.fill("input[name=password]", person.password)
        page.click("button[type=submit]")
        page.wait_for_selector("#home:not([hidden])", timeout=10_000)
        page.wait_for_timeout(300)
        assert page.url.startswith(live_server), page.url
        assert "EVIL" not in page.content()
    finally:
        context.close()


def test_login_still_follows_a_path_of_this_site(browser, live_server, people):
    context = browser.new_context()
    page = context.new_page()
    try:
        page.goto(f"{live_server}/?next=%2Fupload.html%3Fchunk%3D1")
        person = people["demonstrator"]
        page.fill("input[name=username]", person.username)
        page.fill("input[name=password]", person.password)
        page.click("button[type=submit]")
        page.wait_for_url(f"{live_server}/upload.html?chunk=1", timeout=10_000)
    finally:
        context.close()


# --- 9: login throttling ------------------------------------------------------------------------


@pytest.fixture
def fresh_throttle():
    from server.auth import login_throttle

    login_throttle.clear()
    yield login_throttle
    login_throttle.clear()


def test_failed_logins_are_throttled_per_account(client, people, fresh_throttle):
    person = people["demonstrator"]
    codes = [
        client.post("/api/auth/login", json={"username": person.username, "password": f"guess-{i}"}).status_code
        for i in range(12)
    ]
    assert codes[:5] == [401] * 5
    assert 429 in codes[5:] and codes.count(401) <= 7
    r = client.post("/api/auth/login", json={"username": person.username, "password": person.password})
    assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1 and "try again" in detail(r)
    # another account from elsewhere is not locked out by it
    other = people["annotator"]
    r = client.post("/api/auth/login", json={"username": other.username, "password": other.password})
    assert r.status_code == 200


def test_failed_logins_are_throttled_per_address(client, people, fresh_throttle):
    from server.settings import get_settings

    limit = get_settings().login_max_failures_per_address
    for i in range(limit):  # a spray over many names from one address
        assert client.post("/api/auth/login", json={"username": f"nobody{i}", "password": "x" * 8}).status_code == 401
    person = people["admin"]
    r = client.post("/api/auth/login", json={"username": person.username, "password": person.password})
    assert r.status_code == 429


def test_throttle_backoff_grows_and_expires():
    from server.auth import LoginThrottle

    t = LoginThrottle()
    keys = [("user:a", 3)]
    for k in range(3):
        assert t.retry_after(keys, 60, now=100.0 + k) == 0
        t.failed(["user:a"], now=100.0 + k)
    assert t.retry_after(keys, 60, now=102.5) == pytest.approx(1.5)  # 2 s after the last failure
    t.failed(["user:a"], now=105.0)
    assert t.retry_after(keys, 60, now=105.0) == pytest.approx(4.0)
    assert t.retry_after(keys, 60, now=200.0) == 0  # the window passed


# --- 11: upload quotas, expiry, metadata checked at creation ------------------------------------


def create(client, person, length: int, meta: str | None = None):
    return client.post(
        "/api/uploads",
        headers={
            **person.headers,
            **TUS,
            "Upload-Length": str(length),
            "Upload-Metadata": meta or f"task {b64('push')}",
        },
    )


def test_open_uploads_and_reserved_bytes_have_per_user_quotas(client, people):
    from server.settings import get_settings

    settings = get_settings()
    d, a = people["demonstrator"], people["annotator"]
    for _ in range(settings.max_open_uploads):
        assert create(client, d, 1000).status_code == 201
    r = create(client, d, 1000)
    assert r.status_code == 429 and "unfinished uploads" in detail(r) and r.headers["Retry-After"]
    assert create(client, a, 1000).status_code == 201  # another user's quota is their own
    big, admin = settings.max_upload_bytes, people["admin"]
    n = settings.max_open_upload_bytes // big
    for _ in range(n):
        assert create(client, admin, big).status_code == 201
    r = create(client, admin, big)
    assert r.status_code == 429 and "reserve" in detail(r)


def test_abandoned_uploads_expire(client, people, db):
    from server.models import Upload, UploadStatus, utcnow
    from server.queue import sweep_once
    from server.settings import get_settings

    person = people["demonstrator"]
    r = create(client, person, 1000)
    assert (
        r.status_code == 201
        and "Upload-Expires" in r.headers
        and "expiration" in client.options("/api/uploads").headers["Tus-Extension"]
    )
    url = r.headers["Location"]
    up_id = url.rsplit("/", 1)[1]
    part = get_settings().upload_dir / f"{up_id}.part"
    assert part.exists()
    db.get(Upload, up_id).updated_at = utcnow() - timedelta(hours=get_settings().upload_expiry_hours + 1)
    db.commit()
    r = client.head(url, headers={**person.headers, **TUS})
    assert r.status_code == 410
    assert sweep_once()["expired_uploads"] == 1
    db.expire_all()
    assert db.get(Upload, up_id).status == UploadStatus.terminated and not part.exists()
    assert create(client, person, 1000).status_code == 201  # it no longer counts against the quota


def test_unknown_device_is_refused_at_creation(client, people):
    r = create(client, people["demonstrator"], 1000, f"task {b64('push')},device {b64('no-such-phone')}")
    assert r.status_code == 400 and "Unknown device" in detail(r)


# --- 12: malformed input gets a 4xx, never a 500 ------------------------------------------------


def test_nul_bytes_in_tus_metadata_are_refused_at_creation(client, people):
    person = people["demonstrator"]
    meta = f"task {b64('push')},filename {base64.b64encode(b'clip' + bytes([0]) + b'.mp4').decode()}"
    r = create(client, person, 1000, meta)
    assert r.status_code == 400 and "control characters" in detail(r)
    r = post_video(client, person, b"x" * 100, scene="a\x00b")
    assert r.status_code == 422


def test_unicode_digits_in_offsets_and_lengths(client, people):
    person = people["demonstrator"]
    r = client.post(
        "/api/uploads",
        headers={**person.headers, **TUS, "Upload-Length": "²".encode(), "Upload-Metadata": f"task {b64('push')}"},
    )
    assert r.status_code == 400
    url = create(client, person, 1000).headers["Location"]
    for bad in ("²", "٣", "1" * 30, "-1", ""):
        r = client.patch(url, headers={**person.headers, **OCTETS, "Upload-Offset": bad.encode()}, content=b"abc")
        assert r.status_code == 409, (bad, r.text)


def test_artifact_names_with_nul_or_too_long(client, people, processed_demo):
    demo = processed_demo()
    h = people["annotator"].headers
    for name in ("%00", "frames/small/%00.jpg", "frames/small/" + "a" * 5000 + ".jpg", "a" * 5000):
        r = client.get(f"/api/demos/{demo.id}/artifacts/{name}", headers=h)
        assert r.status_code == 404, (name[:40], r.status_code)
        detail(r)


@pytest.mark.parametrize(
    "path",
    [
        "/api/demos/{big}",
        "/api/users/{big}",
        "/api/jobs/{big}",
        "/api/demos?offset={big}",
        "/api/users?offset={big}",
        "/api/demos?owner_id={big}",
        "/api/labels/next?skip=1:{big}",
        "/api/demos/{big}/timeline",
    ],
)
def test_integers_beyond_64_bits(path, client, people):
    big = str(2**70)
    r = client.get(path.format(big=big), headers=people["admin"].headers)
    assert r.status_code < 500, (path, r.status_code, r.text[:200])
    if r.status_code >= 400:
        detail(r)


# --- 13: passwords, resets, page spellings, headers, a bad database URL -------------------------


@pytest.mark.parametrize("password", ["password", "12345678", "qwertyuiop", "aaaaaaaaaa", "abcdefgh", "iloveyou1"])
def test_common_passwords_are_refused(password, client, people):
    r = client.post(
        "/api/users",
        json={"username": "ann3", "role": "annotator", "password": password},
        headers=people["admin"].headers,
    )
    assert r.status_code == 422, password
    r = client.patch(
        f"/api/users/{people['demonstrator'].id}", json={"password": password}, headers=people["admin"].headers
    )
    assert r.status_code == 422, password


def test_a_password_reset_ends_the_users_sessions_and_tokens(client, people, fresh_throttle):
    from fastapi.testclient import TestClient

    person = people["demonstrator"]
    browser = TestClient(client.app)
    assert browser.post("/api/auth/login", json={"username": person.username, "password": person.password}).is_success
    assert browser.get("/api/auth/me").status_code == 200
    r = client.patch(
        f"/api/users/{person.id}", json={"password": "a-fresh-strong-one"}, headers=people["admin"].headers
    )
    assert r.status_code == 200
    assert browser.get("/api/auth/me").status_code == 401  # the session is gone
    assert client.get("/api/auth/me", headers=person.headers).status_code == 401  # and the token
    r = client.post("/api/auth/login", json={"username": person.username, "password": "a-fresh-strong-one"})
    assert r.status_code == 200


@pytest.mark.parametrize(
    "spelling",
    ["//review.html", "/review.html/", "/./review.html", "/x/../review.html", "///label.html", "/demo.html/."],
)
def test_guarded_pages_have_one_spelling(spelling, live_server):
    with httpx.Client(follow_redirects=True, timeout=10) as c:
        r = c.send(c.build_request("GET", httpx.URL(live_server).copy_with(raw_path=spelling.encode())))
    assert r.url.path == "/", (spelling, r.url)  # sent to log in, never the page itself
    assert "next=" in str(r.url)


def test_security_headers(client, people):
    for path in ("/", "/upload.html", "/api/auth/me", "/api/nothing"):
        r = client.get(path)
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["x-frame-options"] == "SAMEORIGIN"
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'self'" in csp and "default-src 'self'" in csp
        assert "'unsafe-inline'" not in csp.split("script-src", 1)[1].split(";")[0]


def test_a_bad_database_url_is_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEMOAT_")}
    env.update(DEMOAT_DATABASE_URL="postgresql+psycopg://nobody@127.0.0.1:1/nothing", PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "up", "--data-dir", str(tmp_path / "d")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=60,
    )
    assert out.returncode != 0
    err = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(err) == 1, out.stderr
    assert "DEMOAT_DATABASE_URL=postgresql+psycopg://nobody@127.0.0.1:1/nothing" in err[0]
    assert "Traceback" not in out.stderr


# --- 10: the data directory is the owner's alone ------------------------------------------------


def test_data_directory_is_tightened_and_new_files_are_owner_only(tmp_path):
    from server.bootstrap import secure_data_dir

    data = tmp_path / "data"
    (data / "blobs").mkdir(parents=True)
    old = data / "blobs" / "video.mp4"
    old.write_bytes(b"x")
    os.chmod(old, 0o644)
    os.chmod(data, 0o755)
    umask = os.umask(0o022)
    try:
        secure_data_dir(data)
        (data / "new.sqlite").write_bytes(b"y")
        made = data / "uploads"
        made.mkdir()
    finally:
        os.umask(umask)
    for p in (data, data / "blobs", old, data / "new.sqlite", made):
        assert stat.S_IMODE(p.stat().st_mode) & 0o077 == 0, (p, oct(p.stat().st_mode))


def assert_owner_only(root) -> None:
    """Every file and directory under ``root``: no group or other permission bits."""
    loose = [
        (str(p), oct(stat.S_IMODE(p.lstat().st_mode)))
        for p in [root, *root.rglob("*")]
        if not p.is_symlink() and stat.S_IMODE(p.lstat().st_mode) & 0o077
    ]
    assert loose == []
