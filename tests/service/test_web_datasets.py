"""The datasets and policies pages in a real browser (Playwright driving Debian's Chromium), with the
real worker: an admin builds a dataset from the form (a refused protocol first, its message shown
beside the form), sees it become ready with its counts and sample frames drawn, launches a tiny
training run from the page (a refused one first), follows the job's loss curve on the policies page,
finds the policy with its metrics and held-out predictions, and accepts it (a stale button's 409
shown first); a long run's curve drawn live and the run cancelled from the page; both pages at
desktop and phone width, with no page errors; a demonstrator gets 403 on both."""

from __future__ import annotations

import time

import httpx
import pytest

from tests.helpers import ARTIFACTS, DESK, PHONE, accept_demo, login, wait_for

TINY = {"steps": "8", "batch_size": "4", "checkpoint_every": "4", "eval_every": "4"}


def samples_drawn(page, n: int = 3) -> None:
    # polled from here: the pages' CSP forbids the string evaluation that wait_for_function uses
    wait_for(lambda: page.locator("#samples canvas[data-drawn='1']").count() == n, timeout=30, what="sample frames")


def points(page, selector: str, at_least: int) -> None:
    def enough():
        v = page.locator(selector).first.get_attribute("data-points")
        return v is not None and int(v) >= at_least

    wait_for(enough, timeout=30, what=f"{at_least} points plotted in {selector}")


WIDER = """[...document.querySelectorAll('body *')].filter((e) => e.getBoundingClientRect().right > innerWidth + 1
  && !e.closest('.scroll')).slice(0, 8).map((e) => e.tagName + '#' + e.id + '.' + e.className)"""


def fits_the_phone(page) -> None:
    assert page.evaluate("document.documentElement.scrollWidth") <= 390, page.evaluate(WIDER)


def watch(page) -> list[str]:
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return errors


@pytest.mark.slow
def test_an_admin_builds_a_dataset_trains_on_it_and_accepts_the_policy_from_the_pages(
    browser, live_server, people, processed_demo, celery_worker
):
    ARTIFACTS.mkdir(exist_ok=True)
    admin = people["admin"]
    for scene in ("kitchen", "kitchen", "garage"):
        accept_demo(httpx.Client(base_url=live_server), processed_demo, people["annotator"], scene)
    context = browser.new_context(**DESK)
    page = context.new_page()
    errors = watch(page)
    login(page, live_server, admin, "/datasets.html")
    page.wait_for_selector("#known:has-text('3 accepted demos')")
    assert "garage (1)" in page.inner_text("#known") and "can (3)" in page.inner_text("#known")

    # a protocol that cannot work is refused, with the API's words beside the form
    page.fill("input[name=name]", "push, garage held out")
    page.fill("input[name=test_scenes]", "moon")
    page.click("#create-send")
    page.wait_for_selector("#create-error:has-text('test split would be empty')")
    assert page.locator("#datasets tbody tr[data-dataset]").count() == 0

    page.fill("input[name=test_scenes]", "garage")
    page.fill("input[name=val_fraction]", "0")
    page.select_option("select[name=missing_gripper]", "open")
    page.click("#create-send")
    page.wait_for_selector("#datasets tr[data-dataset][data-status=building], #datasets tr[data-status=ready]")
    assert page.inner_text("#create-error") == ""
    page.wait_for_selector("#datasets tr[data-dataset][data-status=ready]", timeout=300_000)
    row = page.locator("#datasets tr[data-dataset]").first
    assert "v1" in row.inner_text() and "push, garage held out" in row.inner_text()
    ds = httpx.get(f"{live_server}/api/datasets", headers=admin.headers).json()[0]
    assert ds["content_hash"][:12] in row.inner_text()
    splits = page.locator("table[data-counts=split]").inner_text()
    assert "test\t1" in splits and "train\t2" in splits, splits
    assert "garage\t1" in page.locator("table[data-counts=scene]").inner_text()
    assert "can\t3" in page.locator("table[data-counts=object]").inner_text()
    samples_drawn(page)
    assert page.get_attribute("#download", "href") == f"/api/datasets/{ds['id']}/download"
    page.screenshot(path=str(ARTIFACTS / "datasets-desk.png"), full_page=True)

    # training: refused parameters first, then a tiny run
    page.click("#train-checkpoints summary")
    page.fill("#train input[name=steps]", "0")
    page.click("#train-send")
    page.wait_for_selector("#train-status:has-text('steps must be a whole number')")
    # the window changing size redraws the samples and leaves the form's answer alone
    size = page.viewport_size
    page.set_viewport_size({"width": size["width"] - 120, "height": size["height"]})
    time.sleep(0.6)  # past the page's 200 ms resize debounce
    samples_drawn(page)
    assert "steps must be a whole number" in page.inner_text("#train-status")
    page.set_viewport_size(size)
    for name, value in TINY.items():
        page.fill(f"#train input[name={name}]", value)
    assert page.is_checked("#train input[value=crop]") and page.is_checked("#train input[value=jitter]")
    assert not page.is_checked("#train input[value=zoom]")  # beyond the paper's set: only when asked for
    page.check("#train input[value=zoom]")
    page.click("#train-input summary")  # the policy sees this and the last step's frames; idle steps teach the gripper
    page.select_option("#train select[name=history]", "2")
    page.select_option("#train select[name=idle]", "gripper")
    page.select_option("#train select[name=mixture]", "5")  # the translation as a mixture of Gaussians
    page.click("#train-send")
    page.wait_for_selector("#train-follow")
    job_id = int(page.get_attribute("#train-follow", "href").split("job=")[1])
    job = httpx.get(f"{live_server}/api/jobs/{job_id}", headers=admin.headers).json()
    assert job["params"]["steps"] == 8 and job["params"]["augmentations"] == ["crop", "jitter", "zoom"]
    assert job["params"]["preprocess"] == {"size": 240, "crop": 224, "history": 2}
    assert job["params"]["idle_steps"] == "gripper" and job["params"]["min_step_norm"] == 0.05
    assert job["params"]["model_params"] == {"mixture": 5}

    page.click("#train-follow")
    page.wait_for_url(f"{live_server}/policies.html?job={job_id}")
    card = page.locator(f".job[data-job='{job_id}']")
    card.wait_for()
    page.wait_for_selector(f".job[data-job='{job_id}'][data-status=succeeded]", timeout=600_000)
    points(page, f".job[data-job='{job_id}'] canvas", 8)
    assert "policy v1" in card.inner_text()
    row = page.locator("#policies tr[data-policy='1']")
    row.wait_for()
    assert row.get_attribute("data-status") == "trained"
    p = httpx.get(f"{live_server}/api/policies/1", headers=admin.headers).json()
    bc = p["metrics"]["bc_mse"]["value"]
    assert f"{bc:.4g}"[:4] in row.locator("td.bc").inner_text()
    detail = page.locator("#detail[data-policy='1']")
    detail.wait_for()
    assert p["config"]["model_params"]["history"] == 2 and p["config"]["model_params"]["mixture"] == 5
    meta = page.inner_text("#detail-meta")
    assert "mixture of 5 Gaussians" in meta, meta
    assert "sees 2 steps' frames" in meta and "8 steps" in meta and "input 224 px" in meta, meta
    assert "BC-MSE" in page.inner_text("#metrics") and "gripper F1" in page.inner_text("#metrics")
    points(page, "#policy-curves", 8)
    page.wait_for_selector("#pred-frame[data-frame='0']")
    pred = httpx.get(f"{live_server}/api/policies/1/predictions", headers=admin.headers).json()
    assert page.locator("#plot-dx").get_attribute("data-points") == str(2 * len(pred["frames"]))
    page.locator("body").click(position={"x": 3, "y": 3})
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    page.wait_for_selector("#pred-frame[data-frame='2']")
    assert f"frame 3/{len(pred['frames'])}" in page.inner_text("#pred-info")
    page.wait_for_timeout(500)  # the frame image decoded for the picture
    page.screenshot(path=str(ARTIFACTS / "policies-desk.png"), full_page=True)

    # a stale button: rejected elsewhere meanwhile, so the page's Reject gets 409 and says why
    assert httpx.post(f"{live_server}/api/policies/1/reject", headers=admin.headers).status_code == 200
    row.locator("button.discard").click()
    page.wait_for_selector("#policy-msg:has-text('already rejected')")
    page.locator("#policies tr[data-policy='1'] button.accept").click()
    page.wait_for_selector("#policies tr[data-policy='1'][data-status=accepted]")
    assert "in use" in page.locator("#policies tr[data-policy='1']").inner_text()
    assert "now in use for push" in page.inner_text("#policy-msg")
    got = httpx.get(f"{live_server}/api/policies/1", headers=admin.headers).json()
    assert got["status"] == "accepted" and got["in_use"]

    # a long run shows its live curve while it trains, and the page's Cancel stops it
    long = {"dataset_id": ds["id"], "steps": 100_000, "batch_size": 4, "augmentations": []}
    r = httpx.post(f"{live_server}/api/jobs", headers=admin.headers, json={"kind": "train_policy", "params": long})
    assert r.status_code == 201, r.text
    running = page.locator(f".job[data-job='{r.json()['id']}']")
    page.wait_for_selector(f".job[data-job='{r.json()['id']}'][data-status=running]", timeout=120_000)
    points(page, f".job[data-job='{r.json()['id']}'] canvas", 1)
    # the curve and the job's message come from separate polls: the message may still say it is
    # fetching the dataset when the first point is drawn, so wait for it to count the steps
    page.wait_for_selector(f".job[data-job='{r.json()['id']}'] .job-message:has-text('step ')")
    assert "ETA" in running.inner_text()
    page.screenshot(path=str(ARTIFACTS / "policies-desk-running.png"), full_page=True)
    running.locator("button.cancel").click()
    page.wait_for_selector(f".job[data-job='{r.json()['id']}'][data-status=cancelled]")
    assert running.locator("button.cancel").is_hidden()
    assert not errors, errors
    context.close()

    # the same pages at phone width
    phone = browser.new_context(**PHONE)
    page = phone.new_page()
    errors = watch(page)
    login(page, live_server, admin, "/datasets.html")
    samples_drawn(page)
    fits_the_phone(page)
    page.screenshot(path=str(ARTIFACTS / "datasets-phone.png"), full_page=True)
    page.goto(f"{live_server}/policies.html")
    page.wait_for_selector("#pred-frame[data-frame='0']")
    points(page, "#policy-curves", 8)
    fits_the_phone(page)
    page.wait_for_timeout(500)
    page.screenshot(path=str(ARTIFACTS / "policies-phone.png"), full_page=True)
    assert not errors, errors
    phone.close()


def test_a_demonstrator_cannot_reach_the_datasets_and_policies_pages(browser, live_server, people):
    context = browser.new_context()
    page = context.new_page()
    login(page, live_server, people["demonstrator"], "/upload.html")
    for path in ("/datasets.html", "/policies.html"):
        resp = page.goto(f"{live_server}{path}")
        assert resp.status == 403 and "This page is for admins" in page.inner_text("main"), path
    context.close()
    # without a session: sent to log in and back, however the path is spelled
    r = httpx.get(f"{live_server}/policies.html", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/?next=%2Fpolicies.html"
    with httpx.Client(follow_redirects=True, timeout=10) as c:
        for spelling in ("//datasets.html", "/datasets.html/", "/x/../policies.html"):
            r = c.send(c.build_request("GET", httpx.URL(live_server).copy_with(raw_path=spelling.encode())))
            assert r.url.path == "/" and "next=" in str(r.url), spelling
