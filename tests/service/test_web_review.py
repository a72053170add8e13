"""The review pages in a real browser (Playwright driving Debian's Chromium): an annotator takes a
flagged demo from the queue, the 3D view connects and holds the demo's frames, the scrubber and the
view stay in step, a key press accepts, and the API shows the verdict and its audit entry; a
demonstrator cannot reach the review pages; an admin sees the statistics."""

import httpx

from tests.helpers import ARTIFACTS, DESK, login, wait_for

FLAG = [{"flag": "step_outliers", "reason": "1 step jumps over 4× both neighbours", "frames": [5]}]


def test_an_annotator_reviews_a_flagged_demo_in_3d_and_accepts_it_with_the_keyboard(
        webgl_browser, live_server, people, processed_demo):
    ARTIFACTS.mkdir(exist_ok=True)
    processed_demo(flags=[], scene="kitchen")
    flagged = processed_demo(flags=FLAG, scene="lab")
    a = people["annotator"]
    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, a, "/review.html")
    page.wait_for_selector("#demos tbody tr[data-demo]")
    assert page.locator("#demos tbody tr[data-demo]").count() == 2
    assert "2 waiting for review (1 flagged" in page.inner_text("#queue")
    page.screenshot(path=str(ARTIFACTS / "review-list.png"), full_page=True)

    page.keyboard.press("n")  # the queue serves the flagged demo first
    page.wait_for_url(lambda u: f"/demo.html?id={flagged.id}" in u)
    page.wait_for_selector("#viewer[data-state=connected]", timeout=60_000)
    timeline = httpx.get(f"{live_server}/api/demos/{flagged.id}/timeline", headers=a.headers).json()
    registered = sum(f["registered"] for f in timeline["frames"])
    viewer = page.locator("#viewer")
    assert int(viewer.get_attribute("data-frustums")) == registered
    assert int(viewer.get_attribute("data-points")) > 100
    # viser's own client runs in the frame and has its scene
    frame = page.frame_locator("#viewer-frame")
    frame.locator("canvas").first.wait_for(timeout=30_000)
    assert "step_outliers" in page.inner_text("#flags")

    # scrubber → 3D: the selected frustum follows the keyboard
    page.locator("body").click(position={"x": 5, "y": 5})
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    assert page.locator("body").get_attribute("data-frame") == "3"
    page.wait_for_selector("#viewer[data-selected='3']", timeout=10_000)
    page.keyboard.press("Shift+ArrowRight")  # to the next flagged frame
    assert page.locator("body").get_attribute("data-frame") == "5"
    page.wait_for_timeout(1500)  # let the frame and the 3D view settle for the picture
    page.screenshot(path=str(ARTIFACTS / "review-demo.png"), full_page=True)

    page.keyboard.press("a")
    page.wait_for_selector("body[data-status=accepted]")
    d = httpx.get(f"{live_server}/api/demos/{flagged.id}", headers=a.headers).json()
    assert d["status"] == "accepted" and d["verdict"]["verdict"] == "accept"
    audit = httpx.get(f"{live_server}/api/review/audit", headers=people["admin"].headers,
                      params={"demo_id": flagged.id}).json()
    assert audit["total"] == 1 and audit["items"][0]["reviewer"] == a.username
    assert audit["items"][0]["flags"] == ["step_outliers"]
    assert "annotator1: accept" in page.inner_text("#audit")

    page.keyboard.press("u")  # undo, then discard with a reason
    page.wait_for_selector("body[data-status=needs_review]")
    page.select_option("#reason", "trajectory_jumps")
    page.locator("body").click(position={"x": 5, "y": 5})
    page.keyboard.press("d")
    page.wait_for_selector("body[data-status=discarded]")
    page.screenshot(path=str(ARTIFACTS / "review-discarded.png"), full_page=True)
    assert not errors, errors
    context.close()


def test_the_3d_view_answers_a_frustum_pick_on_the_page(webgl_browser, live_server, people, processed_demo):
    """3D → scrubber: a pick in the view (the frustum's click handler) moves the page's frame."""
    from server.viewer import registry

    d = processed_demo(flags=[])
    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, people["annotator"], f"/demo.html?id={d.id}")
    page.wait_for_selector("#viewer[data-state=connected]", timeout=60_000)
    sid = page.locator("#viewer-frame").get_attribute("src").split("/")[2]
    session = registry.get(sid)
    assert session is not None and session.clients() == 1
    session.select(7, "viewer")  # what the frustum's on_click calls
    wait_for(lambda: page.locator("body").get_attribute("data-frame") == "7", timeout=10, what="the page to follow")
    context.close()


def test_a_demonstrator_cannot_reach_the_review_pages_and_learns_why_a_demo_was_discarded(
        webgl_browser, live_server, people, processed_demo):
    d = processed_demo(flags=[])
    r = httpx.post(f"{live_server}/api/demos/{d.id}/reviews", headers=people["annotator"].headers,
                   json={"verdict": "discard", "reason": "bad_video", "comment": "lens covered at the end"})
    assert r.status_code == 201
    context = webgl_browser.new_context()
    page = context.new_page()
    login(page, live_server, people["demonstrator"], "/upload.html")
    mine = page.locator(f"#mine li[data-demo='{d.id}']")
    mine.wait_for()
    assert "discarded: dark, blurred, covered lens or dropped frames" in mine.inner_text()
    assert "lens covered at the end" in mine.inner_text()
    for path in ("/review.html", f"/demo.html?id={d.id}"):
        resp = page.goto(f"{live_server}{path}")
        assert resp.status == 403 and "Not for your role" in page.inner_text("main")
    page.screenshot(path=str(ARTIFACTS / "review-forbidden.png"))
    context.close()


def test_an_admin_sees_review_statistics(webgl_browser, live_server, people, processed_demo):
    d = processed_demo(flags=FLAG)
    r = httpx.post(f"{live_server}/api/demos/{d.id}/reviews", headers=people["annotator"].headers,
                   json={"verdict": "discard", "reason": "trajectory_jumps"})
    assert r.status_code == 201
    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, people["admin"], "/review.html")
    page.wait_for_selector("#stats:not([hidden])")
    text = page.inner_text("#stats")
    assert "1 demos judged, 1 discarded" in text and "step_outliers" in text and "annotator1" in text
    page.screenshot(path=str(ARTIFACTS / "review-stats.png"), full_page=True)
    context.close()
