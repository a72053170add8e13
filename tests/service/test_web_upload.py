"""The phone-sized upload page in a real browser (Playwright driving Debian's Chromium)."""

import hashlib

from server.models import Demo
from tests.helpers import ARTIFACTS, PHONE, login


def test_phone_upload_survives_a_dropped_connection(browser, live_server, people, sim_videos, db):
    ARTIFACTS.mkdir(exist_ok=True)
    video = sim_videos["push"] / "video.mp4"
    context = browser.new_context(**PHONE)
    page = context.new_page()
    login(page, live_server, people["demonstrator"], "/upload.html?chunk=65536")
    assert page.locator("#file").get_attribute("accept") == "video/*"
    assert page.locator("#file").get_attribute("capture") is not None
    seen = []

    def flaky(route):
        req = route.request
        seen.append(req.method)
        if req.method == "PATCH" and seen.count("PATCH") == 2:
            route.abort("connectionreset")  # the phone loses its connection mid-chunk
        else:
            route.continue_()

    page.route("**/api/uploads/*", flaky)
    console = []
    page.on("console", lambda m: console.append(m.text))
    page.set_input_files("#file", str(video))
    page.select_option("#task", "push")
    page.fill("input[name=objects]", "red cube")
    page.click("#send")
    try:
        page.wait_for_selector("#status:text-matches('demo [0-9]+', 'i')", timeout=60_000)
    except Exception:
        raise AssertionError(f"{page.inner_text('#status')!r} {seen} {console}") from None
    assert seen.count("PATCH") >= 3 and "HEAD" in seen[seen.index("PATCH") + 1 :]  # it asked where to resume
    page.screenshot(path=str(ARTIFACTS / "upload-phone.png"), full_page=True)
    demo = db.query(Demo).one()
    assert demo.sha256 == hashlib.sha256(video.read_bytes()).hexdigest() and demo.objects == ["red cube"]
    page.wait_for_selector(f"#mine li[data-demo='{demo.id}']")
    # no horizontal scrolling on a phone
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    context.close()


def test_upload_resumes_after_a_page_reload(browser, live_server, people, sim_videos, db):
    video = sim_videos["stack"] / "video.mp4"
    context = browser.new_context(**PHONE)
    page = context.new_page()
    url = "/upload.html?chunk=65536&retries=0"
    login(page, live_server, people["demonstrator"], url)
    patches = []

    def cut_after_first(route):
        if route.request.method == "PATCH":
            patches.append(1)
            if len(patches) > 1:
                route.abort("internetdisconnected")
                return
        route.continue_()

    page.route("**/api/uploads/*", cut_after_first)
    page.set_input_files("#file", str(video))
    page.select_option("#task", "stack")
    page.click("#send")
    page.wait_for_selector("#status:has-text('Upload stopped')", timeout=30_000)
    page.unroute("**/api/uploads/*")
    page.reload()
    page.set_input_files("#file", str(video))
    page.select_option("#task", "stack")
    page.click("#send")
    page.wait_for_selector("#status:has-text('Resuming the earlier upload')", timeout=10_000)
    page.wait_for_selector("#status:text-matches('demo [0-9]+', 'i')", timeout=60_000)
    demo = db.query(Demo).one()
    assert demo.sha256 == hashlib.sha256(video.read_bytes()).hexdigest()
    context.close()


def test_rejected_upload_shows_the_reason(browser, live_server, people, tmp_path):
    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video\n" * 100)
    context = browser.new_context(**PHONE)
    page = context.new_page()
    login(page, live_server, people["demonstrator"])
    page.set_input_files("#file", str(bad))
    page.click("#send")
    page.wait_for_selector("#status.error", timeout=30_000)
    assert "not a video we can read" in page.inner_text("#status")
    page.screenshot(path=str(ARTIFACTS / "upload-rejected.png"), full_page=True)
    context.close()
