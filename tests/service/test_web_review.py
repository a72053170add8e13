"""The review pages in a real browser (Playwright driving Debian's Chromium): an annotator takes a
flagged demo from the queue, the 3D view connects and holds the demo's frames, the scrubber and the
view stay in step, a key press accepts, and the API shows the verdict and its audit entry; a
demonstrator cannot reach the review pages; an admin sees the statistics. D never picks a discard
reason by itself; leaving the page hands the demo back to the queue; the keys are listed on `?`.
The plots put each quantity on its own axis with ticks, units, a zero line and the frame cursor;
viser's own controls stay out of the 3D view, which enlarges, has a colour legend and marks the
page's frame in a colour no other frame has; a verdict's confirmation shows on a laptop's screen;
the list fits a phone."""

import httpx

from tests.helpers import ARTIFACTS, DESK, PHONE, login, wait_for

FLAG = [{"flag": "step_outliers", "reason": "1 step jumps over 4× both neighbours", "frames": [5]}]
# what a camera turning on the spot gives (../shared/data/video/tum-fr1-rpy): a split trajectory with jumps
ROTATION_DOMINANT = [
    {"flag": "split_trajectory", "reason": "the trajectory falls into 3 separate pieces", "frames": [12, 30]},
    *FLAG,
]
LAPTOP = {"viewport": {"width": 1440, "height": 900}}
VISER_CONTROLS = ("Save Canvas", "Dev Settings", "Reset View", "ws://")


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
    assert "Trajectory jumps" in page.inner_text("#flags")  # the flag's title, not its code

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
    assert "discarded" in mine.inner_text() and "dark, blurred, covered lens or dropped frames" in mine.inner_text()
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
    # (30 s: the release is a keepalive fetch on beforeunload and pagehide, slow on a loaded 2-core CI machine)
    wait_for(lambda: claimed_by(live_server, a, d.id) is None, timeout=30, what="the claim to be released")
    # so another reviewer is not locked out
    assert httpx.post(f"{live_server}/api/review/{d.id}/claim", headers=admin.headers).status_code == 200
    assert httpx.post(f"{live_server}/api/review/{d.id}/release", headers=admin.headers).status_code == 204
    assert not errors, errors
    context.close()

    # closing the tab: the same
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id)
    assert claimed_by(live_server, a, d.id) == a.id
    page.close(run_before_unload=True)
    wait_for(lambda: claimed_by(live_server, a, d.id) is None, timeout=30, what="the claim to be released on close")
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


def plot_state(page, plot_id):
    return page.evaluate(
        "id => { const d = document.getElementById(id).dataset;"
        " return {axes: d.axes, x: d.xTicks, y: d.yTicks, zero: d.zero, cursor: d.cursor, points: d.points}; }",
        plot_id,
    )


def test_the_plots_put_each_quantity_on_its_own_axis_with_the_frame_cursor(
    webgl_browser, live_server, people, processed_demo
):
    d = processed_demo(flags=ROTATION_DOMINANT)
    a = people["annotator"]
    frames = httpx.get(f"{live_server}/api/demos/{d.id}/timeline", headers=a.headers).json()["frames"]
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id, LAPTOP)
    page.wait_for_selector("#plot-motion[data-points]")
    units = {
        "plot-motion": "× largest step",
        "plot-turn": "degrees",
        "plot-brightness": "grey level",
        "plot-sharpness": "mean |gradient|",
        "plot-registered": "pose",
    }
    for plot_id, unit in units.items():
        st = plot_state(page, plot_id)
        assert st["axes"] == f"time (s) | {unit}", st
        assert len(st["x"].split()) >= 3 and len(st["y"].split(" | ")) >= 2, st
        assert int(st["points"]) > 0 and float(st["cursor"]) == frames[0]["stamp"], st
    # a signed quantity has its zero line inside the range; magnitudes start at zero on the axis
    assert plot_state(page, "plot-motion")["zero"] == "line"
    assert plot_state(page, "plot-turn")["zero"] in ("axis", "line")
    brightness = plot_state(page, "plot-brightness")
    assert brightness["zero"] == "axis" and int(brightness["y"].split(" | ")[-1]) >= 200  # the full 0–255 scale
    assert plot_state(page, "plot-registered")["y"] == "none | found"  # 100 % is not drawn like 0
    # no detector: said in words, no empty gripper legend
    assert page.locator("#plot-gripper").is_hidden()
    assert "No gripper labels" in page.inner_text("#no-gripper")
    # the cursor follows the frame, and a click on a plot moves the frame
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    wait_for(lambda: float(plot_state(page, "plot-turn")["cursor"]) == frames[2]["stamp"], what="the cursor")
    box = page.locator("#plot-sharpness").bounding_box()
    page.locator("#plot-sharpness").click(position={"x": box["width"] - 20, "y": box["height"] / 2})
    assert int(page.locator("body").get_attribute("data-frame")) > len(frames) * 3 // 4
    # a rotation-dominant demo's flags say why it is unreliable, in the registry's words
    flags = page.inner_text("#flags")
    assert "Trajectory split" in flags and "Trajectory jumps" in flags and "turns on the spot" in flags
    assert "Unreliable because" in flags
    page.screenshot(path=str(ARTIFACTS / "review-demo-plots.png"), full_page=True)
    assert not errors, errors
    context.close()


def viser_frame(page):
    return wait_for(lambda: next((f for f in page.frames if "/viewer/" in f.url), None), what="viser's frame")


def shown(frame, text):
    """Texts of viser's client a person can see: laid out, not clipped away, topmost at their centre."""
    return frame.evaluate(
        """text => [...document.querySelectorAll('body *')].filter((e) => {
            const words = [...e.childNodes].filter((n) => n.nodeType === 3).map((n) => n.textContent);
            const own = (e instanceof HTMLInputElement ? e.value : '') + words.join('');
            if (!own || !own.includes(text)) return false;
            const r = e.getBoundingClientRect();
            if (r.width < 1 || r.height < 1) return false;
            const top = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
            return !!top && (top === e || e.contains(top) || top.contains(e));
        }).length""",
        text,
    )


def test_the_3d_view_keeps_viser_controls_out_of_the_way_enlarges_and_explains_its_colours(
    webgl_browser, live_server, people, processed_demo
):
    from server.viewer import FLAGGED, SELECTED, SELECTED_GROWTH, registry, time_colour

    # the selection's colour is no frame's: not on the time scale, not the flagged red
    scale = [time_colour(k / 200) for k in range(201)] + [FLAGGED]
    assert min(sum((a - b) ** 2 for a, b in zip(c, SELECTED, strict=True)) ** 0.5 for c in scale) > 150

    d = processed_demo(flags=FLAG)
    a = people["annotator"]
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id, LAPTOP)
    page.wait_for_selector("#viewer[data-state=connected]", timeout=60_000)
    frame = viser_frame(page)
    frame.locator("canvas").first.wait_for(timeout=30_000)
    wait_for(lambda: shown(frame, "Colours") + shown(frame, "Connected") > 0, what="viser's panel")
    for text in VISER_CONTROLS:
        assert shown(frame, text) == 0, text
    small = page.locator("#viewer-frame").bounding_box()
    # a narrower window: under 576 px viser turns its panel into a phone's bottom sheet, opened
    page.set_viewport_size({"width": 1000, "height": 900})
    wait_for(lambda: page.locator("#viewer-frame").bounding_box()["width"] < 560, what="a narrow view")
    wait_for(lambda: shown(frame, "Colours") > 0, what="the panel's colour line")
    for text in VISER_CONTROLS:
        assert shown(frame, text) == 0, text
    page.screenshot(path=str(ARTIFACTS / "review-demo-narrow.png"))
    page.set_viewport_size(LAPTOP["viewport"])
    wait_for(lambda: page.locator("#viewer-frame").bounding_box()["width"] == small["width"], what="the view back")

    # the legend is the view's own colours
    legend = page.locator("#viewer-legend")
    assert legend.is_visible() and "first frame" in legend.inner_text() and "flagged" in legend.inner_text()
    swatch = page.locator("#swatch-selected").evaluate("e => getComputedStyle(e).backgroundColor")
    assert swatch == f"rgb({SELECTED[0]}, {SELECTED[1]}, {SELECTED[2]})"

    # the page's frame is magenta and larger in the view; the one before gets its own look back
    sid = page.locator("#viewer-frame").get_attribute("src").split("/")[2]
    session = registry.get(sid)
    before, after = sorted(session.frustums)[1:3]  # two reconstructed frames
    for k in (before, after):
        while int(page.locator("body").get_attribute("data-frame")) < k:
            page.keyboard.press("ArrowRight")
        page.wait_for_selector(f"#viewer[data-selected='{k}']", timeout=10_000)
    shown_now, left = session.frustums[after], session.frustums[before]
    assert tuple(shown_now.color) == SELECTED and tuple(left.color) == session.colours[before]
    assert abs(shown_now.scale - SELECTED_GROWTH * left.scale) < 1e-9

    page.click("#viewer-wide")
    page.wait_for_selector("#viewer[data-size=wide]")
    wait_for(lambda: page.locator("#viewer-frame").bounding_box()["width"] > 2 * small["width"], what="a wide view")
    wide = page.locator("#viewer-frame").bounding_box()
    assert wide["width"] > 1.9 * small["width"] and wide["height"] > small["height"] + 150, (small, wide)
    assert page.evaluate("document.documentElement.scrollWidth") <= 1440
    page.wait_for_timeout(1000)  # viser lays itself out for the wider frame
    for text in VISER_CONTROLS:
        assert shown(frame, text) == 0, text
    page.screenshot(path=str(ARTIFACTS / "review-demo-wide.png"))
    page.click("#viewer-wide")
    page.wait_for_selector("#viewer[data-size=normal]")

    page.click("#viewer-full")
    wait_for(lambda: page.evaluate("document.fullscreenElement?.id") == "viewer", what="full screen")
    wait_for(lambda: page.locator("#viewer-frame").bounding_box()["height"] > 700, what="the view to fill the screen")
    page.screenshot(path=str(ARTIFACTS / "review-demo-fullscreen.png"))
    page.click("#viewer-full")
    wait_for(lambda: page.evaluate("document.fullscreenElement") is None, what="leaving full screen")
    assert not errors, errors
    context.close()


def in_view(page, selector, height):
    box = page.locator(selector).last.bounding_box()
    return box is not None and box["height"] > 0 and box["y"] >= 0 and box["y"] + box["height"] <= height


def test_a_verdicts_confirmation_and_audit_trail_show_on_a_laptop_screen(
    webgl_browser, live_server, people, processed_demo
):
    d = processed_demo(flags=FLAG)
    a = people["annotator"]
    context, page, errors = open_demo(webgl_browser, live_server, a, d.id, LAPTOP)
    page.keyboard.press("a")
    page.wait_for_selector("body[data-status=accepted]")
    page.wait_for_selector("#audit li")
    wait_for(lambda: in_view(page, "#verdict-status", 900) and in_view(page, "#audit li", 900), what="the feedback")
    assert "Accepted" in page.inner_text("#verdict-status")
    page.screenshot(path=str(ARTIFACTS / "review-demo-verdict.png"))
    page.evaluate("window.scrollTo(0, 0)")
    page.keyboard.press("u")
    page.wait_for_selector("body[data-status=needs_review]")
    wait_for(lambda: in_view(page, "#verdict-status", 900), what="the undo's confirmation")
    assert "undone" in page.inner_text("#verdict-status")
    assert not errors, errors
    context.close()


def test_the_review_list_fits_a_phone(webgl_browser, live_server, people, processed_demo):
    first = processed_demo(flags=FLAG, scene="a-kitchen-with-a-rather-long-scene-name")
    processed_demo(flags=[], scene="lab")
    context = webgl_browser.new_context(**PHONE)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, people["annotator"], "/review.html")
    page.wait_for_selector("#demos tbody tr[data-demo]")
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    assert page.locator("#demos").bounding_box()["width"] <= 390
    # each demo a card whose lines are labelled with the column names
    labels = page.locator("#demos tbody tr[data-demo] td").evaluate_all(
        "cells => cells.map((c) => getComputedStyle(c, '::before').content)"
    )
    assert '"Status"' in labels and '"Flags"' in labels
    # sorting without the header
    page.select_option("#sort-select", "id asc")
    wait_for(
        lambda: page.locator("#demos tbody tr[data-demo]").first.get_attribute("data-demo") == str(first.id),
        what="the list sorted by id",
    )
    page.screenshot(path=str(ARTIFACTS / "review-list-phone-cards.png"), full_page=True)
    assert not errors, errors
    context.close()
