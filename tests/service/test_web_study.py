"""A policy study on the policies page in a real browser: a tiny study (four augmentation sets × two
data fractions, two training steps a run) through the API and the real worker; the page draws the
paper's heatmap over augmentation pairs — each value the mean of the stored runs, equal to what
the job's own summary says, missing pairs drawn as missing, a colour legend from the lowest to the
highest value — and the data-fraction curve with its axes, units, one line per augmentation set and
random actions for scale. Desktop and phone width."""

from __future__ import annotations

import httpx
import pytest

from tests.helpers import ARTIFACTS, DESK, PHONE, accept_demo, build_push_dataset, login, wait_job

GRID = [[], ["flip"], ["crop"], ["crop", "flip"]]
FRACTIONS = [0.75, 1.0]


def fmt3(v: float) -> str:
    """The page's three significant digits (JavaScript's toPrecision(3))."""
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:#.3g}"


@pytest.mark.slow
def test_a_study_shows_its_heatmap_and_data_fraction_curve(browser, live_server, people, processed_demo, celery_worker):
    admin = people["admin"]
    api = httpx.Client(base_url=live_server, timeout=30)
    for scene in ("kitchen",) * 4 + ("garage",):  # four to train on: 75 % of them is three
        accept_demo(api, processed_demo, people["annotator"], scene)
    params = {"dataset_id": build_push_dataset(api, admin), "grid": GRID, "fractions": FRACTIONS, "steps": 2}
    r = api.post(
        "/api/jobs", headers=admin.headers, json={"kind": "policy_study", "params": {**params, "batch_size": 4}}
    )
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]

    context = browser.new_context(**DESK)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, admin, "/policies.html")
    card = f".study[data-job='{job_id}']"
    page.wait_for_selector(card)
    job = wait_job(api, admin, job_id)
    assert job["status"] == "succeeded", job["error"]
    res = job["result"]
    assert res["runs"] == 8 and not res["skipped"], res["skipped"]
    page.wait_for_selector(f"{card}[data-status=succeeded][data-runs='8']", timeout=30_000)

    # the heatmap: crop and flip occur, so a 2×2 lower triangle and "none"; each value the job's own mean
    names = res["augmentations"]
    crop, flip = names.index("crop"), names.index("flip")
    heat = res["heatmap_bc_mse"]
    cells = page.locator(f"{card} svg.study-heatmap g.cell")
    assert sorted(cells.evaluate_all("(gs) => gs.map((g) => g.dataset.cell)")) == ["crop", "crop+flip", "flip", "none"]
    for key, want in (
        ("crop", heat[crop][crop]),
        ("flip", heat[flip][flip]),
        ("crop+flip", heat[crop][flip]),
        ("none", res["none_bc_mse"]),
    ):
        g = page.locator(f"{card} svg.study-heatmap g.cell[data-cell='{key}']")
        assert float(g.get_attribute("data-value")) == pytest.approx(want, rel=1e-9), key
        assert g.locator("text").text_content() == fmt3(want), key
        assert "BC-MSE" in g.locator("title").text_content()
    values = [heat[crop][crop], heat[flip][flip], heat[crop][flip], res["none_bc_mse"]]
    ticks = page.locator(f"{card} svg.study-heatmap text.legend-tick").all_text_contents()
    assert ticks[0] == fmt3(min(values)) and ticks[-1] == fmt3(max(values))  # the legend spans what is shown
    fills = {
        page.locator(f"{card} g.cell[data-cell='{k}'] rect").get_attribute("fill") for k in ("crop", "flip", "none")
    }
    assert len(fills) == 3  # three different values, three colours

    # the curve: one line per augmentation set through its fractions, axes with units, random for scale
    series = page.locator(f"{card} svg.study-curve g.series")
    assert sorted(series.evaluate_all("(gs) => gs.map((g) => g.dataset.series)")) == [
        "crop",
        "crop+flip",
        "flip",
        "none",
    ]
    curve = res["fraction_curve_bc_mse"]
    for key, by_fraction in curve.items():
        dots = page.locator(f"{card} svg.study-curve g.series[data-series='{key}'] circle")
        got = dots.evaluate_all("(cs) => cs.map((c) => [Number(c.dataset.fraction), Number(c.dataset.value)])")
        assert [f for f, _ in got] == sorted(float(f) for f in by_fraction), key
        for f, v in got:
            assert v == pytest.approx(by_fraction[f"{f:g}"], rel=1e-9), (key, f)
    text = page.locator(f"{card} svg.study-curve").text_content()
    assert "training data, % of the training split" in text and "BC-MSE, held-out split" in text
    assert page.locator(f"{card} svg.study-curve text.x-tick").all_text_contents() == ["75 %", "100 %"]
    runs = api.get(f"/api/jobs/{job_id}/study", headers=admin.headers).json()["runs"]
    random = sum(r["random_bc_mse"]["value"] for r in runs) / len(runs)
    worst = max(v for by_fraction in curve.values() for v in by_fraction.values())
    # random actions for scale: a dashed line when within 3x the worst run, else said in the legend
    assert page.locator(f"{card} svg.study-curve line.random-line").count() == (random <= 3 * worst)
    assert f"random actions: {fmt3(random)}" in page.inner_text(f"{card} .study-legend")
    assert "8 runs scored on the test split" in page.inner_text(f"{card} .study-msg")
    ARTIFACTS.mkdir(exist_ok=True)
    page.locator(card).screenshot(path=str(ARTIFACTS / "policies-study-desk.png"))

    phone = browser.new_context(**PHONE)
    mobile = phone.new_page()
    login(mobile, live_server, admin, "/policies.html")
    mobile.wait_for_selector(f"{card}[data-runs='8'] svg.study-curve")
    assert mobile.evaluate("document.documentElement.scrollWidth") <= 390
    mobile.locator(card).screenshot(path=str(ARTIFACTS / "policies-study-phone.png"))
    phone.close()
    assert not errors, errors
    context.close()
