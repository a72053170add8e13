"""The phone-sized upload page in a real browser (Playwright driving Debian's Chromium)."""

import hashlib

from server.models import Demo
from tests.helpers import ARTIFACTS, PHONE, login, make_video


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
    page.select_option("#task", "push")
    page.click("#send")
    page.wait_for_selector("#status.error", timeout=30_000)
    assert "not a video we can read" in page.inner_text("#status")
    page.screenshot(path=str(ARTIFACTS / "upload-rejected.png"), full_page=True)
    context.close()


def test_the_form_asks_for_the_task_clears_after_an_upload_and_names_a_re_upload(
    browser, live_server, people, tmp_path, db
):
    video = make_video(tmp_path / "take.mp4")
    context = browser.new_context(**PHONE)
    page = context.new_page()
    login(page, live_server, people["demonstrator"])
    assert page.input_value("#task") == ""  # "choose…": nothing is pushed by default
    page.set_input_files("#file", str(video))
    page.click("#send")
    page.wait_for_selector("#status.error:text('Choose the task you demonstrated')")

    page.select_option("#task", "stack")
    page.fill("input[name=scene]", "garage")
    page.click("#send")
    page.wait_for_selector("#status:text-matches('^Demo [0-9]+', '')", timeout=60_000)
    demo = db.query(Demo).one()
    assert (demo.task.value, demo.scene) == ("stack", "garage")
    # the form is ready for the next demonstration
    assert page.input_value("#task") == "" and page.input_value("input[name=scene]") == ""
    assert page.evaluate("document.getElementById('file').files.length") == 0
    # one bar per stage, named
    page.wait_for_selector("#stages li[data-stage='probe'] progress")
    names = [li.get_attribute("data-stage") for li in page.locator("#stages li").all()]
    assert names[:2] == ["probe", "frames"] and "quality" in names

    page.set_input_files("#file", str(video))
    page.select_option("#task", "stack")
    page.click("#send")
    page.wait_for_selector(f"#status:text('This video was uploaded before: it is demo {demo.id}')", timeout=60_000)
    assert "ok" not in (page.get_attribute("#status", "class") or "")  # not said as a success of its own
    assert db.query(Demo).count() == 1
    page.screenshot(path=str(ARTIFACTS / "upload-again-phone.png"), full_page=True)
    context.close()
