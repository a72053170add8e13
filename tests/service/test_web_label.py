"""The labelling page in a real browser: an annotator labels a frame with the mouse and keyboard;
the page says where it stands (nothing to label, saved, what training needs), never carries the
gripper state over from another frame, and shares the demo page's key map and `?` overlay."""

from __future__ import annotations

import json

import httpx

from tests.helpers import ARTIFACTS, PHONE, login, make_demo, wait_for

DESKTOP = {"viewport": {"width": 1280, "height": 800}}


def screen_point(page, u: float, v: float, size=(320, 240)) -> tuple[float, float]:
    """Where a frame pixel is on screen with the page's fitted view (the frame centred in the canvas)."""
    r = page.evaluate(
        "(() => { const b = document.getElementById('stage').getBoundingClientRect();"
        " return [b.left, b.top, b.width, b.height]; })()"
    )
    s = min(r[2] / size[0], r[3] / size[1])
    ox, oy = (r[2] - size[0] * s) / 2, (r[3] - size[1] * s) / 2
    return r[0] + ox + (u + 0.5) * s, r[1] + oy + (v + 0.5) * s


def until(page, js: str, timeout: float = 30, what: str = "the page") -> None:
    """Poll a JS expression from here: the pages' CSP forbids the string evaluation that
    Playwright's wait_for_function uses."""
    wait_for(lambda: page.evaluate(js), timeout=timeout, what=what)


def pressed_gripper(page) -> str | None:
    return page.evaluate(
        "(() => { const b = document.querySelector('#gripper [aria-pressed=true]'); return b ? b.dataset.g : null; })()"
    )


def test_annotator_labels_a_frame_with_mouse_and_keyboard(
    browser,
    live_server,
    people,
    sim_videos,
    db,  # noqa: F811
    tmp_path,
):
    ann = people["annotator"]
    d = make_demo(db, people["demonstrator"].id, sim_videos["stack"], "garage", tmp_path)
    ep = sim_videos["stack"]
    api = httpx.Client(base_url=live_server, headers=ann.headers)
    fj = api.get(f"/api/demos/{d}/artifacts/frames.json").json()
    meta = json.loads((ep / "meta.json").read_text())
    tips = meta["frames"][fj["frames"][2]["index"]]["fingertips"]
    (lu, lv), (ru, rv) = [(t["u"], t["v"]) for t in tips]

    context = browser.new_context(**DESKTOP)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, ann, f"/label.html?demo={d}&frame=2")
    page.wait_for_selector("#stage[data-frame='2']")
    until(page, "document.getElementById('where').textContent.includes('frame 3 of')")
    assert "0 / 155 labelled" in page.inner_text("#goal-text")

    page.mouse.click(*screen_point(page, lu, lv))
    page.mouse.click(*screen_point(page, ru, rv))
    page.keyboard.press("v")  # the right tip (the active one after placing it) is occluded
    page.keyboard.press("c")  # gripper closed
    page.screenshot(path=str(ARTIFACTS / "label-frame.png"))
    page.keyboard.press("s")
    page.wait_for_selector("#status:text('Saved frame 3')")
    until(page, "document.getElementById('goal-text').textContent.startsWith('1 / 155')")

    lab = api.get(f"/api/labels/demos/{d}/frames/2").json()
    assert lab["labelled_by"] == ann.username and lab["gripper"] == 1
    (a, b) = lab["tips"]
    # a click lands within about one screen pixel: at this zoom one frame pixel is ~2.7 screen pixels
    assert abs(a["u"] - lu) < 0.7 and abs(a["v"] - lv) < 0.7 and a["visibility"] == "visible", (a, lu, lv)
    assert abs(b["u"] - ru) < 0.7 and abs(b["v"] - rv) < 0.7 and b["visibility"] == "occluded", (b, ru, rv)

    # zoom at the left tip: the point under the cursor stays put, so a click there keeps the tip
    x, y = screen_point(page, lu, lv)
    page.mouse.move(x, y)
    page.mouse.wheel(0, -800)
    page.mouse.click(x + 30, y + 30)  # misplace the left tip (the nearer one) while zoomed in
    page.keyboard.press("z")  # undo puts it back
    page.mouse.click(x, y)  # and clicking the same spot re-places it
    page.keyboard.press("Control+z")
    page.screenshot(path=str(ARTIFACTS / "label-zoomed.png"))
    page.keyboard.press("d")  # D is discard on the demo page: never a frame step here
    page.wait_for_timeout(300)
    assert page.get_attribute("#stage", "data-frame") == "2"
    page.keyboard.press("ArrowRight")  # nothing changed: moves on without saving
    page.wait_for_selector("#stage[data-frame='3']")
    # frame 2 was saved "closed": the new frame does not inherit it, its gripper state is unset
    assert pressed_gripper(page) == "" and "not set" in page.inner_text("#gripper-note")
    assert api.get(f"/api/labels/demos/{d}/frames/3").status_code == 404
    assert api.get(f"/api/labels/demos/{d}/frames/2").json()["updated_at"] == lab["updated_at"]

    # a frame with one tip out of view: place the left, mark the right out of frame, open, Enter
    page.keyboard.press("0")
    page.mouse.click(*screen_point(page, 100, 120))
    page.keyboard.press("v")  # the right tip, not placed: V marks it out of frame
    page.keyboard.press("o")
    page.keyboard.press("Enter")  # save, then the next frame to label
    until(page, "document.getElementById('stage').dataset.frame !== '3'")
    lab3 = api.get(f"/api/labels/demos/{d}/frames/3").json()
    assert lab3["gripper"] == 0 and lab3["tips"][1]["visibility"] == "out_of_frame"
    assert abs(lab3["tips"][0]["u"] - 100) < 0.7 and abs(lab3["tips"][0]["v"] - 120) < 0.7
    nxt = int(page.get_attribute("#stage", "data-frame"))
    status = page.inner_text("#status")  # the save is confirmed, then why this frame is next
    assert nxt not in (2, 3) and "Saved frame 4 (open)" in status and "spread" in status, status
    assert pressed_gripper(page) == ""  # not "open" from the frame just saved
    page.screenshot(path=str(ARTIFACTS / "label-next.png"))
    assert errors == []
    context.close()


def test_admin_trains_and_accepts_a_detector_then_labels_with_its_guess(
    browser,
    live_server,
    people,  # noqa: F811
    sim_videos,
    db,
    tmp_path,
    celery_worker,
):
    from tests.helpers import truth

    admin = people["admin"]
    d = make_demo(db, people["demonstrator"].id, sim_videos["push"], "kitchen", tmp_path)
    api = httpx.Client(base_url=live_server, headers=admin.headers)
    fj = api.get(f"/api/demos/{d}/artifacts/frames.json").json()
    for i in range(0, len(fj["frames"]), 6):
        assert api.put(f"/api/labels/demos/{d}/frames/{i}", json=truth(sim_videos["push"], fj, i)).status_code == 201
    context = browser.new_context(**DESKTOP)
    page = context.new_page()
    login(page, live_server, admin, f"/label.html?demo={d}&frame=1&train_steps=15")
    page.wait_for_selector("#stage[data-frame='1']")
    page.click("#models-panel summary")
    page.wait_for_selector("#models li:text('None trained yet')")
    page.click("#train")
    page.wait_for_selector("#train-status.ok:text('made a new detector')", timeout=240_000)
    page.click("#models li[data-version='1'] button:text('accept')")
    page.wait_for_selector("#models li.in-use[data-version='1']")
    page.wait_for_selector("#model-badge:text('assisted by detector v1')")
    page.keyboard.press("n")  # the detector's least confident frame, its guess pre-filled
    until(page, "document.getElementById('stage').dataset.frame !== '1'")
    page.wait_for_selector("#origin:text('Pre-filled by detector v1')")
    assert "least confident" in page.inner_text("#status")
    page.screenshot(path=str(ARTIFACTS / "label-assisted.png"))
    frame = int(page.get_attribute("#stage", "data-frame"))
    pred = api.get(f"/api/labels/demos/{d}").json()["frames"][frame]["prediction"]
    page.keyboard.press("s")  # accept the guess as it is
    page.wait_for_selector(f"#status:text('Saved frame {frame + 1}')")
    lab = api.get(f"/api/labels/demos/{d}/frames/{frame}").json()
    assert [(t["u"], t["v"]) for t in lab["tips"]] == [(t["u"], t["v"]) for t in pred["tips"]]
    assert lab["gripper"] == pred["gripper"] and lab["labelled_by"] == admin.username
    context.close()


def test_nothing_to_label_says_so_without_loading(browser, live_server, people):
    context = browser.new_context(**DESKTOP)
    page = context.new_page()
    login(page, live_server, people["annotator"], "/label.html")
    page.wait_for_selector("#status:text('Nothing left to label')")
    assert "Loading" not in page.inner_text(".label-panel")
    page.screenshot(path=str(ARTIFACTS / "label-empty.png"))
    context.close()


def test_the_train_button_says_what_it_needs_before_it_is_pressed(
    browser, live_server, people, sim_videos, db, tmp_path
):
    from tests.helpers import truth

    admin = people["admin"]
    d = make_demo(db, people["demonstrator"].id, sim_videos["push"], "kitchen", tmp_path)
    api = httpx.Client(base_url=live_server, headers=admin.headers)
    fj = api.get(f"/api/demos/{d}/artifacts/frames.json").json()
    for i in range(3):
        assert api.put(f"/api/labels/demos/{d}/frames/{i}", json=truth(sim_videos["push"], fj, i)).status_code == 201
    context = browser.new_context(**DESKTOP)
    page = context.new_page()
    login(page, live_server, admin, f"/label.html?demo={d}&frame=4")
    page.wait_for_selector("#stage[data-frame='4']")
    page.click("#models-panel summary")
    page.wait_for_selector("#train-why:text('there are 3')")
    assert page.locator("#train").is_disabled()
    assert "at least 8 labelled frames with both gripper states" in page.inner_text("#train-why")
    page.screenshot(path=str(ARTIFACTS / "label-train-needs.png"), full_page=True)
    context.close()


def test_the_label_page_lists_its_keys_on_question_mark(browser, live_server, people, sim_videos, db, tmp_path):
    ann = people["annotator"]
    d = make_demo(db, people["demonstrator"].id, sim_videos["stack"], "garage", tmp_path)
    for name, size in (("desk", DESKTOP), ("phone", PHONE)):
        context = browser.new_context(**size)
        page = context.new_page()
        errors = []
        page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
        login(page, live_server, ann, f"/label.html?demo={d}&frame=1")
        page.wait_for_selector("#stage[data-frame='1']")
        page.screenshot(path=str(ARTIFACTS / f"label-{name}.png"), full_page=True)
        if name == "desk":
            page.keyboard.press("?")
            help_ = page.locator("#keys-help")
            help_.wait_for(state="visible")
            text = help_.inner_text()
            assert "previous / next frame" in text and "save" in text and "accept" not in text
            page.screenshot(path=str(ARTIFACTS / "label-keys.png"))
            page.keyboard.press("ArrowRight")  # the overlay takes the keys while it is open
            page.wait_for_timeout(300)
            assert page.get_attribute("#stage", "data-frame") == "1"
            page.keyboard.press("Escape")
            help_.wait_for(state="hidden")
            page.keyboard.press("ArrowRight")
            page.wait_for_selector("#stage[data-frame='2']")
        assert errors == []
        context.close()


def test_the_admins_training_error_shows_beside_the_train_button(
    browser, live_server, people, sim_videos, db, tmp_path
):
    from tests.helpers import truth

    admin = people["admin"]
    d = make_demo(db, people["demonstrator"].id, sim_videos["push"], "kitchen", tmp_path)
    api = httpx.Client(base_url=live_server, headers=admin.headers)
    fj = api.get(f"/api/demos/{d}/artifacts/frames.json").json()
    for i in range(0, len(fj["frames"]), 6):
        assert api.put(f"/api/labels/demos/{d}/frames/{i}", json=truth(sim_videos["push"], fj, i)).status_code == 201
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    page = context.new_page()
    # 5 steps is below the API's least (10): the job is refused with a 422
    login(page, live_server, admin, f"/label.html?demo={d}&frame=1&train_steps=5")
    page.wait_for_selector("#stage[data-frame='1']")
    page.click("#models-panel summary")
    page.wait_for_selector("#train:not([disabled])")
    page.click("#train")
    page.wait_for_selector("#train-status.error:text('steps must be a whole number from 10')")
    box = page.locator("#train-status").bounding_box()
    train = page.locator("#train").bounding_box()
    assert box is not None and 0 <= box["y"] and box["y"] + box["height"] <= 900, box  # on screen
    assert 0 < box["y"] - train["y"] < 150, (box, train)  # beside the button, not below the fold
    page.screenshot(path=str(ARTIFACTS / "label-train-error.png"))
    context.close()
