"""The results page in a real browser: deployments recorded as the worker records them (policies
with their recipes and offline metrics, episodes with the simulator's partial success) shown as
the paper's table — each row's partial and full success with its Wilson interval, BC-MSE, random
over policy — and two charts: success against the training data, one line per recipe, and success
against offline BC-MSE, every point at its rate with its interval's whiskers. The task selector
switches to stack's rows and its partial success (grasped). Desktop and phone width; a demonstrator
gets 403."""

from __future__ import annotations

import httpx
import pytest

from core.evaluation import wilson_interval
from tests.helpers import ARTIFACTS, DESK, PHONE, login, record_deployment

PUSH = [  # version, augmentations, fraction, BC-MSE, successes out of 10, reached out of 10
    (1, [], 0.1, 0.030, 0, 2),
    (2, [], 1.0, 0.020, 3, 7),
    (3, ["crop", "jitter"], 0.1, 0.028, 1, 3),
    (4, ["crop", "jitter"], 1.0, 0.024, 6, 9),
]


@pytest.mark.slow
def test_the_results_page_shows_the_papers_table_and_charts(browser, live_server, people):
    ARTIFACTS.mkdir(exist_ok=True)
    jobs = {}
    for version, augs, fraction, bc, wins, reached in PUSH:
        jobs[version] = record_deployment(
            version=version,
            augmentations=augs,
            fraction=fraction,
            bc_mse=bc,
            random_bc_mse=0.6,
            successes=[k < wins for k in range(10)],
            milestones=[k < reached for k in range(10)],
        )
    # v4 and v3 as one policy (an ensemble) on five crops of each frame: its own recipe line, no
    # offline error of its own
    ensemble = record_deployment(
        version=4,
        successes=[k < 8 for k in range(10)],
        milestones=[k < 9 for k in range(10)],
        ensemble_with=(3,),
        test_crops=5,
    )
    stack = record_deployment(
        version=5,
        model="spatial",
        augmentations=("rotate", "jitter"),
        bc_mse=0.03,
        successes=[True, False, False],
        milestones=[True, True, False],
        task="stack",
    )
    admin = people["admin"]
    context = browser.new_context(**DESK)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, admin, "/results.html")
    page.wait_for_selector("body[data-rows='5']")
    assert page.locator("header nav a[href='/results.html'][aria-current=page]").count() == 1
    assert page.inner_text(".milestone-head") == "Partial: reached"

    api = httpx.get(f"{live_server}/api/evaluations?task=push", headers=admin.headers).json()["items"]
    for version, augs, fraction, bc, wins, reached in PUSH:
        tr = page.locator(f"#results tr[data-job='{jobs[version]}']")
        lo, hi = wilson_interval(wins, 10)
        assert tr.locator("td.success .rate-figure").inner_text() == (
            f"{wins}/10 = {round(100 * wins / 10)} % [{round(100 * lo)} %, {round(100 * hi)} %]"
        )
        assert tr.locator("td.milestone").get_attribute("data-count") == str(reached)
        assert tr.locator("td.success svg.rate-bar line.whisker").count() == 3
        assert tr.locator("td.augs").inner_text() == (" + ".join(augs) or "naive")
        assert tr.locator("td.fraction").inner_text() == f"{round(100 * fraction)} %"
        assert tr.locator("td.ratio").inner_text() == f"{0.6 / bc:.1f}×"
        # the failures: reached but short of the target, or never near the object
        modes = dict(
            tr.locator("td.modes div").evaluate_all("(ds) => ds.map((d) => [d.dataset.mode, +d.dataset.count])")
        )
        want = {"pushed it short of the target or off line": reached - wins, "never near the object": 10 - reached}
        assert modes == {k: v for k, v in want.items() if v}
        row = next(r for r in api if r["job_id"] == jobs[version])
        assert tr.locator("td.bc-mse").inner_text().startswith(f"{row['policy']['bc_mse']:.3g}")

    tr = page.locator(f"#results tr[data-job='{ensemble}']")
    assert tr.locator("td.version").inner_text() == "v4 + v3"
    assert tr.locator("td.bc-mse").inner_text().endswith("(v4 alone)")
    assert tr.locator("td.ratio").inner_text() == f"{0.6 / 0.024:.1f}× (v4 alone)"

    # success against the data fraction: one line per recipe, a point per deployment at its rate
    fraction = page.locator("svg.results-fraction-chart")
    assert sorted(fraction.locator("g.series").evaluate_all("(gs) => gs.map((g) => g.dataset.series)")) == [
        "paper · crop + jitter · sim",
        "paper · crop + jitter · sim · ensemble of 2 · 5 test crops",
        "paper · naive · sim",
    ]
    points = fraction.locator("g.point").evaluate_all(
        "(ps) => ps.map((p) => [+p.dataset.x, +p.dataset.rate, p.querySelectorAll('line.whisker').length])"
    )
    assert sorted(points) == sorted([[f, w / 10, 3] for _, _, f, _, w, _ in PUSH] + [[1.0, 0.8, 3]])
    assert fraction.locator("polyline").count() == 2
    ticks = fraction.locator("text.x-tick").evaluate_all("(ts) => ts.map((t) => t.textContent)")
    assert "10 %" in ticks and "100 %" in ticks and "log scale" in fraction.inner_html()
    # success against offline BC-MSE: a point per deployment at its policy's BC-MSE (not the ensemble's)
    offline = page.locator("svg.results-offline-chart g.point")
    got = offline.evaluate_all("(ps) => ps.map((p) => [+p.dataset.x, +p.dataset.rate])")
    assert sorted(got) == sorted([bc, w / 10] for _, _, _, bc, w, _ in PUSH)
    page.screenshot(path=str(ARTIFACTS / "results-desk.png"), full_page=True)

    # stack: its own rows and its own partial success
    page.select_option("#task", "stack")
    page.wait_for_selector("body[data-rows='1']")
    assert page.inner_text(".milestone-head") == "Partial: grasped"
    tr = page.locator(f"#results tr[data-job='{stack}']")
    assert tr.locator("td.milestone .rate-figure").inner_text().startswith("2/3 = 67 %")
    assert tr.locator("td.model").inner_text() == "spatial"
    assert page.url.endswith("?task=stack")
    assert not errors, errors
    context.close()

    phone = browser.new_context(**PHONE)
    mobile = phone.new_page()
    login(mobile, live_server, admin, "/results.html?task=push")
    mobile.wait_for_selector("body[data-rows='5']")
    wider = mobile.evaluate(
        "[...document.querySelectorAll('body *')].filter((e) => e.getBoundingClientRect().right > innerWidth + 1"
        " && !e.closest('.scroll')).map((e) => e.tagName + '.' + e.className)"
    )
    assert mobile.evaluate("document.documentElement.scrollWidth") <= 390, wider
    mobile.screenshot(path=str(ARTIFACTS / "results-phone.png"), full_page=True)
    phone.close()

    demo = people["demonstrator"]
    context = browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, demo, "/upload.html")
    resp = page.goto(f"{live_server}/results.html")
    assert resp.status == 403 and "This page is for admins" in page.inner_text("main")
    context.close()
