"""The review pages in a real browser (Playwright driving Debian's Chromium): an annotator takes a
flagged demo from the queue, the 3D view connects and holds the demo's frames, the scrubber and the
view stay in step, a key press accepts, and the API shows the verdict and its audit entry; a
demonstrator cannot reach the review pages; an admin sees the statistics. D never picks a discard
reason by itself; leaving the page hands the demo back to the queue; the keys are listed on `?`."""

import httpx

from tests.helpers import ARTIFACTS, DESK, PHONE, login, wait_for

FLAG = [{"flag": "step_outliers", "reason": "1 step jumps over 4× both neighbours", "frames": [5]}]


def test_an_annotator_reviews_a_flagged_demo_in_3d_and_accepts_it_with_the_keyboard(
    webgl_browser, live_server, people, processed_demo
):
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
    audit = httpx.get(
        f"{live_server}/api/review/audit", headers=people["admin"].headers, params={"demo_id": flagged.id}
    ).json()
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
    """3D → scrubber: a mouse click on a frustum in the view moves the page's frame to that frame.

    The test aims the view's camera at one frame's frustum (as a person would orbit to it), then
    clicks the middle of the canvas: viser's pick, the frustum's click handler, the session, the
    page's poll, the scrubber."""
    import time

    import numpy as np

    from server.viewer import registry

    d = processed_demo(flags=[])
    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, people["annotator"], f"/demo.html?id={d.id}")
    page.wait_for_selector("#viewer[data-state=connected]", timeout=60_000)
    sid = page.locator("#viewer-frame").get_attribute("src").split("/")[2]
    session = registry.get(sid)
    assert session is not None and session.clients() == 1
    timeline = httpx.get(f"{live_server}/api/demos/{d.id}/timeline", headers=people["annotator"].headers).json()
    # the last frame: no later frustum stands in front of its picture
    target = [f for f in timeline["frames"] if f["registered"]][-1]
    R, c = np.array(target["R"]), np.array(target["c"])
    size = float(np.linalg.norm(np.ptp(np.array([f["c"] for f in timeline["frames"] if f["registered"]]), 0))) * 0.05
    (client,) = session.server.get_clients().values()
    image = c + R[:, 2] * size  # the frustum's picture, a frustum's length in front of its apex
    client.camera.up_direction = -R[:, 1]
    client.camera.position = image + R[:, 2] * 2.5 * size  # looking back at the picture, close up
    client.camera.look_at = image
    time.sleep(1.5)  # the browser renders the new view
    canvas = page.frame_locator("#viewer-frame").locator("canvas").first
    box = canvas.bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    wait_for(lambda: session.selected_by == "viewer", timeout=20, what="the click to reach the frustum's handler")
    picked = session.selected
    # that frustum, or one of the frames just before it: where the hand slows at the end, a dozen
    # frustums overlap within one frustum's length
    assert target["i"] - 12 <= picked <= target["i"], (picked, target["i"])
    wait_for(
        lambda: page.locator("body").get_attribute("data-frame") == str(picked), timeout=10, what="the page to follow"
    )
    page.screenshot(path=str(ARTIFACTS / "review-frustum-pick.png"))
    context.close()


def test_a_demonstrator_cannot_reach_the_review_pages_and_learns_why_a_demo_was_discarded(
    webgl_browser, live_server, people, processed_demo
):
    d = processed_demo(flags=[])
    r = httpx.post(
        f"{live_server}/api/demos/{d.id}/reviews",
        headers=people["annotator"].headers,
        json={"verdict": "discard", "reason": "bad_video", "comment": "lens covered at the end"},
    )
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
    r = httpx.post(
        f"{live_server}/api/demos/{d.id}/reviews",
        headers=people["annotator"].headers,
        json={"verdict": "discard", "reason": "trajectory_jumps"},
    )
    assert r.status_code == 201
    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, people["admin"], "/review.html")
    page.wait_for_selector("#stats:not([hidden])")
    text = page.inner_text("#stats")
    assert "1 demos judged, 1 discarded" in text and "step_outliers" in text and "annotator1" in text
    assert "the trajectory jumps or slips" in text and "trajectory_jumps" not in text  # reasons in words
    page.screenshot(path=str(ARTIFACTS / "review-stats.png"), full_page=True)
    context.close()


def claimed_by(base, person, demo_id):
    return httpx.get(f"{base}/api/demos/{demo_id}", headers=person.headers).json()["claimed_by_id"]


def open_demo(browser, base, person, demo_id, size=DESK):
    context = browser.new_context(**size)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, base, person, f"/demo.html?id={demo_id}")
    page.wait_for_selector("body[data-claimed=mine]")
    page.wait_for_selector("#reason option[value=wrong_scale]", state="attached")
    page.locator("h1").click()  # the page has the focus, nothing in the form does
    return context, page, errors


def test_d_never_picks_a_discard_reason_by_itself(webgl_browser, live_server, people, processed_demo):
    d = processed_demo(flags=FLAG)
    a = people["annotator"]
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id)
    page.keyboard.press("d")  # focuses the reason list; the same press must not pick "dark, blurred…"
    page.wait_for_selector("#verdict-status:text('Pick a reason')")
    assert page.evaluate("document.activeElement.id") == "reason"
    assert page.input_value("#reason") == ""
    page.keyboard.press("d")  # again, now in the list: still no type-ahead
    page.keyboard.press("w")
    assert page.input_value("#reason") == ""
    page.keyboard.press("Enter")  # a discard nobody chose is refused
    page.wait_for_timeout(500)
    assert page.input_value("#reason") == ""
    assert httpx.get(f"{live_server}/api/demos/{d.id}", headers=a.headers).json()["status"] == "needs_review"
    assert httpx.get(f"{live_server}/api/demos/{d.id}/reviews", headers=a.headers).json() == []
    page.select_option("#reason", "wrong_scale")  # a person picks one
    page.keyboard.press("Enter")
    page.wait_for_selector("body[data-status=discarded]")
    reviews = httpx.get(f"{live_server}/api/demos/{d.id}/reviews", headers=a.headers).json()
    assert [(r["verdict"], r["reason"]) for r in reviews] == [("discard", "wrong_scale")]
    # reason codes are shown as words
    assert "the scale drifts or segments disagree" in page.inner_text("#audit")
    assert "wrong_scale" not in page.inner_text("#audit") + page.inner_text("#verdict-status")
    assert not errors, errors
    context.close()


def test_leaving_the_demo_page_releases_the_claim(webgl_browser, live_server, people, processed_demo):
    d = processed_demo(flags=[])
    a, admin = people["annotator"], people["admin"]
    # back to the list: the claim goes with the page
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id)
    assert claimed_by(live_server, a, d.id) == a.id
    assert httpx.post(f"{live_server}/api/review/{d.id}/claim", headers=admin.headers).status_code == 409
    page.click("header a[href='/review.html']")
    page.wait_for_url(lambda u: u.endswith("/review.html"))
    wait_for(lambda: claimed_by(live_server, a, d.id) is None, timeout=10, what="the claim to be released")
    # so another reviewer is not locked out
    assert httpx.post(f"{live_server}/api/review/{d.id}/claim", headers=admin.headers).status_code == 200
    assert httpx.post(f"{live_server}/api/review/{d.id}/release", headers=admin.headers).status_code == 204
    assert not errors, errors
    context.close()

    # closing the tab: the same
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id)
    assert claimed_by(live_server, a, d.id) == a.id
    page.close(run_before_unload=True)
    wait_for(lambda: claimed_by(live_server, a, d.id) is None, timeout=10, what="the claim to be released on close")
    context.close()

    # review time counts from when the page opened
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id)
    page.wait_for_timeout(1500)
    page.keyboard.press("a")
    page.wait_for_selector("body[data-status=accepted]")
    (r,) = httpx.get(f"{live_server}/api/demos/{d.id}/reviews", headers=a.headers).json()
    assert 1.4 <= r["seconds"] < 60, r
    assert not errors, errors
    context.close()


def test_the_demo_page_lists_its_keys_on_question_mark(webgl_browser, live_server, people, processed_demo):
    d = processed_demo(flags=FLAG)
    a = people["annotator"]
    for name, size in (("desk", DESK), ("phone", PHONE)):
        context, page, errors = open_demo(webgl_browser, live_server, a, d.id, size)
        page.wait_for_timeout(800)
        page.screenshot(path=str(ARTIFACTS / f"review-demo-{name}.png"), full_page=True)
        page.keyboard.press("?")
        help_ = page.locator("#keys-help")
        help_.wait_for(state="visible")
        text = help_.inner_text()
        assert "previous / next frame" in text and "accept the demo" in text and "pick a reason" in text
        page.screenshot(path=str(ARTIFACTS / f"review-demo-keys-{name}.png"))
        page.keyboard.press("a")  # the overlay takes the keys: no verdict behind it
        page.keyboard.press("ArrowRight")
        page.wait_for_timeout(400)
        assert page.locator("body").get_attribute("data-status") == "needs_review"
        assert page.locator("body").get_attribute("data-frame") == "0"
        page.keyboard.press("Escape")
        help_.wait_for(state="hidden")
        page.keyboard.press("ArrowRight")  # frames are the arrows, as on the label page
        assert page.locator("body").get_attribute("data-frame") == "1"
        if name == "phone":
            page.click("#keys-button")
            help_.wait_for(state="visible")
            page.click(".keys-help-close")
            help_.wait_for(state="hidden")
        assert not errors, errors
        context.close()
    context = webgl_browser.new_context(**PHONE)
    page = context.new_page()
    login(page, live_server, a, "/review.html")
    page.wait_for_selector("#demos tbody tr[data-demo]")
    page.screenshot(path=str(ARTIFACTS / "review-list-phone.png"), full_page=True)
    context.close()
