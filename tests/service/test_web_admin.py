"""The admin pages and the API behind them: users (create, role, password reset, tokens), jobs
(list with progress, a job's logs, cancel) and a demo's files (listed, the original downloaded);
the shared header on every page, the 403 page's included."""

from __future__ import annotations

import re

import httpx

from tests.helpers import ARTIFACTS, DESK, PHONE, login, make_video, wait_for


def upload(client, person, tmp_path, name="kitchen take 1.mp4") -> dict:
    video = make_video(tmp_path / "v.mp4")
    r = client.post(
        "/api/demos",
        headers=person.headers,
        data={"task": "push", "scene": "kitchen"},
        files={"file": (name, video.read_bytes(), "video/mp4")},
    )
    assert r.status_code == 201, r.text
    return r.json()


# --- the API -----------------------------------------------------------------------------------


def test_an_admin_lists_and_revokes_a_users_tokens(client, people):
    admin, demo = people["admin"], people["demonstrator"]
    listed = {u["username"]: u for u in client.get("/api/users", headers=admin.headers).json()["items"]}
    assert listed[demo.username]["api_tokens"] == 1 and listed[demo.username]["sessions"] == 0
    extra = client.post(f"/api/users/{demo.id}/tokens", json={"name": "phone"}, headers=admin.headers).json()
    tokens = client.get(f"/api/users/{demo.id}/tokens", headers=admin.headers).json()
    assert [t["name"] for t in tokens] == ["test", "phone"]

    r = client.delete(f"/api/users/{demo.id}/tokens/{extra['id']}", headers=admin.headers)
    assert r.status_code == 200 and r.json()["revoked_at"]
    assert client.get("/api/auth/me", headers={"Authorization": f"Bearer {extra['token']}"}).status_code == 401
    assert client.get("/api/auth/me", headers=demo.headers).status_code == 200  # the other token still works
    r = client.delete(f"/api/users/{demo.id}/tokens/{extra['id']}", headers=admin.headers)
    assert r.status_code == 409 and "already revoked" in r.json()["detail"]
    r = client.delete(f"/api/users/{admin.id}/tokens/{extra['id']}", headers=admin.headers)
    assert r.status_code == 404 and "no API token" in r.json()["detail"]
    assert client.get("/api/users/999999/tokens", headers=admin.headers).status_code == 404

    # a browser session too: revoking all ends both
    login = client.post("/api/auth/login", json={"username": demo.username, "password": demo.password})
    assert login.status_code == 200
    client.cookies.clear()
    listed = {u["username"]: u for u in client.get("/api/users", headers=admin.headers).json()["items"]}
    assert listed[demo.username]["sessions"] == 1 and listed[demo.username]["api_tokens"] == 1
    r = client.delete(f"/api/users/{demo.id}/tokens", headers=admin.headers)
    assert r.status_code == 200 and r.json() == {"revoked": 2}
    assert client.get("/api/auth/me", headers=demo.headers).status_code == 401
    r = client.delete(f"/api/users/{admin.id}/tokens", headers=admin.headers)
    assert r.status_code == 409 and "log out instead" in r.json()["detail"]
    assert client.get("/api/auth/me", headers=admin.headers).status_code == 200


def test_an_admin_lists_a_demos_files_and_downloads_the_original(client, people, tmp_path):
    admin, demo = people["admin"], people["demonstrator"]
    d = upload(client, demo, tmp_path)
    r = client.get(f"/api/demos/{d['id']}/files", headers=admin.headers)
    assert r.status_code == 200, r.text
    listing = r.json()
    by_path = {f["path"]: f for f in listing["files"]}
    # the suite's worker may already have probed it: what the pipeline derived is listed beside
    assert "original/video.mp4" in by_path and listing["filename"] == "kitchen take 1.mp4"
    assert all(p == "original/video.mp4" or p.startswith("derived/") for p in by_path), list(by_path)
    original = by_path["original/video.mp4"]
    assert original["size"] == d["size_bytes"]
    assert listing["total_bytes"] == sum(f["size"] for f in listing["files"])

    r = client.get(original["url"], headers=admin.headers)
    assert r.status_code == 200 and r.headers["content-type"] == "video/mp4"
    assert r.content == (tmp_path / "v.mp4").read_bytes()
    disposition = r.headers["content-disposition"]
    assert "attachment" in disposition and "kitchen%20take%201.mp4" in disposition

    for bad in ("derived/nothing.csv", "../1/original/video.mp4", "original//video.mp4"):
        r = client.get(f"/api/demos/{d['id']}/files/{bad}", headers=admin.headers)
        assert r.status_code == 404, (bad, r.status_code)
        assert "has no file" in r.json()["detail"] or "No such path" in r.json()["detail"]
    r = client.get("/api/demos/999999/files", headers=admin.headers)
    assert r.status_code == 404 and r.json()["detail"] == "No demo 999999"
    # the demo's owner is not an admin: 403 whether the demo is theirs or not
    assert client.get(f"/api/demos/{d['id']}/files", headers=demo.headers).status_code == 403


# --- the pages ---------------------------------------------------------------------------------


# what the browser says of every 4xx answer; the 4xx these flows provoke on purpose are checked where they happen
ANSWERED = "Failed to load resource: the server responded with a status of 4"


def watch(page) -> list[str]:
    """Script errors, console errors and missing assets (404 outside the API) on the page."""
    problems: list[str] = []
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on(
        "console",
        lambda m: problems.append(f"console: {m.text}") if m.type == "error" and ANSWERED not in m.text else None,
    )
    page.on(
        "response", lambda r: problems.append(f"404: {r.url}") if r.status == 404 and "/api/" not in r.url else None
    )
    return problems


def test_the_users_page_creates_a_user_changes_the_role_resets_the_password_and_revokes(browser, live_server, people):
    admin = people["admin"]
    api = httpx.Client(base_url=live_server, headers=admin.headers)
    context = browser.new_context(**DESK)
    page = context.new_page()
    problems = watch(page)
    login(page, live_server, admin, "/users.html")
    page.wait_for_selector(f"#users tr[data-user='{admin.id}'] :text('(you)')")

    page.fill("#create input[name=username]", "bad name")
    page.click("#create-send")
    page.wait_for_selector("#create-msg.error:text('A username has')")
    page.fill("#create input[name=username]", "carla")
    page.select_option("#create select[name=role]", "demonstrator")
    page.fill("#create input[name=password]", "a fine long pass")
    page.click("#create-send")
    page.wait_for_selector("#create-msg.ok:text('Created carla')")
    assert page.input_value("#create input[name=username]") == ""  # the form is cleared
    carla = next(u for u in api.get("/api/users").json()["items"] if u["username"] == "carla")
    row = f"#users tr[data-user='{carla['id']}']"

    page.select_option(f"{row} select.role", "annotator")
    page.wait_for_selector("#users-msg:text('carla is now an annotator')")
    assert api.get(f"/api/users/{carla['id']}").json()["role"] == "annotator"

    def logs_in(password: str) -> bool:
        return httpx.post(f"{live_server}/api/auth/login", json={"username": "carla", "password": password}).is_success

    assert logs_in("a fine long pass")
    page.fill(f"{row} form.reset input", "short")
    page.click(f"{row} form.reset button")
    page.wait_for_selector("#users-msg.error:text('8')")
    page.fill(f"{row} form.reset input", "another long pass")
    page.click(f"{row} form.reset button")
    page.wait_for_selector("#users-msg.ok:text('password is reset')")
    assert logs_in("another long pass") and not logs_in("a fine long pass")

    page.click(f"{row} button:text('Tokens…')")
    page.fill(f"tr.tokens-row[data-user='{carla['id']}'] form.issue input", "phone")
    page.click(f"tr.tokens-row[data-user='{carla['id']}'] form.issue button")
    page.wait_for_selector(f"tr.tokens-row[data-user='{carla['id']}'] .secret code")
    secret = page.inner_text(f"tr.tokens-row[data-user='{carla['id']}'] .secret code")
    bearer = {"Authorization": f"Bearer {secret}"}
    assert httpx.get(f"{live_server}/api/auth/me", headers=bearer).json()["username"] == "carla"
    page.screenshot(path=str(ARTIFACTS / "admin-users.png"), full_page=True)
    page.click(f"tr.tokens-row[data-user='{carla['id']}'] button:text('End all sessions')")
    page.wait_for_selector("#users-msg.ok:text('of carla ended')")
    assert httpx.get(f"{live_server}/api/auth/me", headers=bearer).status_code == 401
    page.wait_for_selector(f"{row} td:text('0 API tokens, 0 sessions')")
    assert not problems, problems
    context.close()


def test_the_jobs_page_lists_jobs_shows_a_jobs_logs_and_cancels_it(browser, live_server, people):
    admin = people["admin"]
    api = httpx.Client(base_url=live_server, headers=admin.headers)
    # slow enough to be cancelled whether a worker of an earlier test picks it up (running) or none does (queued)
    job = api.post("/api/jobs", json={"kind": "selftest", "params": {"n": 3, "steps": 300, "sleep_s": 1}}).json()
    context = browser.new_context(**DESK)
    page = context.new_page()
    problems = watch(page)
    login(page, live_server, admin, "/jobs.html")
    row = f"#jobs tr[data-job='{job['id']}']"
    page.wait_for_selector(f"{row} .badge:text-matches('^(queued|running)$')")
    assert page.is_visible(f"{row} progress")
    page.select_option("#status", "failed")
    page.wait_for_selector("#jobs td:text('No jobs match')")
    page.select_option("#status", "")
    page.click(row)
    page.wait_for_selector(f"#detail-title:text('Job {job['id']} · selftest')")
    page.click("#cancel")
    page.wait_for_selector("#detail-msg.ok:text('is cancelled')")
    page.wait_for_selector("#logs li:text('cancelled by admin1')")
    page.wait_for_selector(f"{row} .badge:text('cancelled')")
    assert page.is_hidden("#cancel")
    assert api.get(f"/api/jobs/{job['id']}").json()["status"] == "cancelled"
    page.screenshot(path=str(ARTIFACTS / "admin-jobs.png"), full_page=True)
    assert not problems, problems
    context.close()


def test_the_files_page_lists_a_demos_files_and_downloads_the_original(browser, live_server, people, tmp_path, client):
    admin = people["admin"]
    d = upload(client, people["demonstrator"], tmp_path)
    context = browser.new_context(**PHONE, accept_downloads=True)
    page = context.new_page()
    problems = watch(page)
    login(page, live_server, admin, "/files.html")
    page.fill("#demo", "999999")
    page.click("#pick button")
    page.wait_for_selector("#files-msg.error:text('No demo 999999')")
    page.fill("#demo", str(d["id"]))
    page.click("#pick button")
    page.wait_for_selector("#files li[data-path='original/video.mp4']")
    summary = page.inner_text("#files-summary")
    # the original, and whatever the pipeline derived if a worker of an earlier test is running
    assert re.match(r"\d+ files?, ", summary) and "the original as uploaded" in summary, summary
    with page.expect_download() as dl:
        page.click("#original")
    download = dl.value
    assert download.suggested_filename == "kitchen take 1.mp4"
    assert open(download.path(), "rb").read() == (tmp_path / "v.mp4").read_bytes()
    assert page.url.endswith(f"/files.html?demo={d['id']}")
    assert not problems, problems
    context.close()


def test_every_page_has_the_header_and_the_403_page_too(browser, live_server, people):
    context = browser.new_context(**PHONE)
    page = context.new_page()
    problems = watch(page)
    ann = people["annotator"]
    login(page, live_server, ann, "/label.html")
    page.wait_for_selector("header nav.site-nav a[aria-current=page]:text('Label')")
    assert [a.get_attribute("href") for a in page.locator("header nav.site-nav a").all()] == [
        "/upload.html",
        "/devices.html",
        "/review.html",
        "/label.html",
    ]
    assert page.inner_text("header #who") == "annotator1 (annotator)"
    resp = page.goto(f"{live_server}/datasets.html")
    assert resp.status == 403 and "This page is for admins" in page.inner_text("main")
    page.wait_for_selector("header nav.site-nav a[href='/review.html']")
    assert page.inner_text("header #who") == "annotator1 (annotator)"
    page.screenshot(path=str(ARTIFACTS / "forbidden-phone.png"), full_page=True)
    page.click("header button.logout")
    page.wait_for_selector("#login:not([hidden])")
    wait_for(lambda: page.locator("header nav.site-nav").count() == 0, what="the header without pages")
    page.goto(f"{live_server}/upload.html")
    page.wait_for_url(lambda u: "/?next=" in u)  # logged out: sent to log in
    assert not problems, problems
    context.close()
