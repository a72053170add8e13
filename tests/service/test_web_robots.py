"""The robots and deployments page in a real browser (Playwright driving Debian's Chromium) against a
simulated robot controller in its own process: an admin registers the robot from the form (a wrong
driver and a taken name refused first, the API's words beside the form), sees it online with its
live camera, is refused a deployment while the robot is disarmed (in words), arms it, and presses
the always-visible E-STOP, which the API confirms; when the controller goes away the page says
offline. With the real worker, a tiny policy trained through the API is deployed for one episode
from the page, its video shown and the episode marked by the operator, and the deployment is a row
of the results page. Desktop and phone width; a
demonstrator gets 403."""

from __future__ import annotations

import re

import httpx
import pytest

from core.training import AUGMENTATIONS as PAPER_AUGMENTATIONS
from tests.helpers import (
    ARTIFACTS,
    DESK,
    PHONE,
    accept_demo,
    build_push_dataset,
    login,
    robot_service,
    wait_for,
    wait_job,
)

TOKEN = "robot-token-for-the-page"

WIDER = """[...document.querySelectorAll('body *')].filter((e) => e.getBoundingClientRect().right > innerWidth + 1
  && !e.closest('.scroll')).slice(0, 8).map((e) => e.tagName + '#' + e.id + '.' + e.className)"""


def watch(page) -> list[str]:
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return errors


def in_view(page, selector: str) -> None:
    """The element is inside the viewport as the page stands (scrolled or not)."""
    box = page.locator(selector).first.bounding_box()
    size = page.viewport_size
    assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= size["height"], (selector, box)
    assert box["x"] >= 0 and box["x"] + box["width"] <= size["width"], (selector, box)


def frames(page, robot_id: int, at_least: int) -> None:
    def enough():
        v = page.locator(f".robot[data-robot='{robot_id}'] figure.camera").get_attribute("data-frames")
        return v is not None and int(v) >= at_least

    wait_for(enough, timeout=30, what=f"{at_least} camera frames")


def add_policy(version: int = 1) -> None:
    """A registry entry for the refusals (nothing runs it: the robot's state refuses first)."""
    from server.db import session_scope
    from server.models import Policy, Task

    with session_scope() as s:
        s.add(Policy(version=version, task=Task.push, model="paper", key=f"policies/v{version}"))


def register(page, url: str, name: str = "sim-1", driver: str = "sim") -> None:
    page.fill("#register input[name=name]", name)
    page.fill("#register input[name=url]", url)
    page.select_option("#register select[name=driver]", driver)
    page.fill("#register input[name=token]", TOKEN)
    page.click("#register-send")


@pytest.mark.slow
def test_an_admin_registers_a_robot_arms_it_and_stops_it_from_the_page(browser, live_server, people, tmp_path):
    ARTIFACTS.mkdir(exist_ok=True)
    admin = people["admin"]
    add_policy()
    service = robot_service(tmp_path / "robot", TOKEN)
    url = next(service)
    try:
        context = browser.new_context(**DESK)
        page = context.new_page()
        errors = watch(page)
        login(page, live_server, admin, "/robots.html")
        page.wait_for_selector("#robots-note:has-text('None registered yet')")
        for a in ("/review.html", "/datasets.html", "/policies.html"):
            assert page.locator(f"header nav a[href='{a}']").count() == 1

        # refused registrations, with the API's words beside the form
        register(page, url, driver="xarm7")
        page.wait_for_selector("#register-error:has-text(\"runs the 'sim' driver, not 'xarm7'\")")
        register(page, url, name="no spaces allowed")
        page.wait_for_selector("#register-error:has-text('name: String should match pattern')")
        register(page, url)
        page.wait_for_selector("#register-error:has-text('Registered sim-1: online')")
        robot = httpx.get(f"{live_server}/api/robots", headers=admin.headers).json()[0]
        rid = robot["id"]
        card = f".robot[data-robot='{rid}']"
        page.wait_for_selector(f"{card}[data-online=true][data-armed=false]")
        register(page, url)
        page.wait_for_selector("#register-error:has-text(\"Already registered: A robot named 'sim-1'\")")
        assert "disarmed" in page.inner_text(f"{card} dd[data-field=safety]")
        assert page.inner_text(f"{card} dd[data-field=task]") == "push"
        frames(page, rid, 3)  # the camera refreshes by itself
        assert page.locator(f"{card} figure.camera img").evaluate("i => i.naturalWidth") == 64

        # a deployment refused while the robot is disarmed, and one with a bad field
        page.select_option("#deploy select[name=policy_version]", "1")
        page.select_option("#deploy select[name=robot_id]", str(rid))
        page.click("#deploy-send")
        page.wait_for_selector("#deploy-error:has-text('Refused by the robot')")
        assert "sim-1 is disarmed: an operator must arm it first" in page.inner_text("#deploy-error")
        page.fill("#deploy input[name=episodes]", "0")
        page.click("#deploy-send")
        page.wait_for_selector("#deploy-error:has-text('episodes must be a whole number')")
        page.fill("#deploy input[name=episodes]", "1")
        assert httpx.get(f"{live_server}/api/jobs?kind=deploy_policy", headers=admin.headers).json()["total"] == 0

        # arm, then the big red button: always in view, and the API agrees it stopped
        page.click(f"{card} button[data-cmd=arm]")
        page.wait_for_selector(f"{card}[data-armed=true][data-safety=armed]")
        got = httpx.get(f"{live_server}/api/robots/{rid}", headers=admin.headers).json()
        assert got["status"]["armed"] and not got["status"]["estopped"]
        page.wait_for_timeout(600)  # a fresh camera frame for the picture
        page.screenshot(path=str(ARTIFACTS / "robots-desk.png"), full_page=True)
        estop = f"button.estop[data-robot='{rid}']"
        in_view(page, estop)
        page.mouse.wheel(0, 5000)
        page.wait_for_timeout(200)
        in_view(page, estop)
        assert page.is_enabled(estop)
        page.click(estop)
        page.wait_for_selector(f"{card}[data-safety=estopped][data-armed=false]")
        page.wait_for_selector("#estop-msg:has-text('sim-1 is e-stopped')")
        got = httpx.get(f"{live_server}/api/robots/{rid}", headers=admin.headers).json()
        assert got["status"]["estopped"] and not got["status"]["armed"]
        assert page.is_enabled(estop)  # pressed again, it stops again
        page.click(f"{card} button[data-cmd=arm]")  # refused while e-stopped, in words
        page.wait_for_selector(f"{card} .robot-msg:has-text('Arm refused')")
        page.click(f"{card} button[data-cmd=reset]")
        page.wait_for_selector(f"{card}[data-safety=disarmed]")
        page.wait_for_selector("#estop-msg", state="hidden")  # the banner goes with the e-stop
        assert not httpx.get(f"{live_server}/api/robots/{rid}", headers=admin.headers).json()["status"]["estopped"]
        page.mouse.wheel(0, -5000)
        page.wait_for_timeout(200)
        page.screenshot(path=str(ARTIFACTS / "robots-desk-estop.png"), full_page=False)

        # the same page at phone width: the e-stop in view at the top and at the bottom
        phone = browser.new_context(**PHONE)
        mobile = phone.new_page()
        phone_errors = watch(mobile)
        login(mobile, live_server, admin, "/robots.html")
        mobile.wait_for_selector(f"{card}[data-online=true]")
        frames(mobile, rid, 2)
        in_view(mobile, estop)
        assert mobile.evaluate("document.documentElement.scrollWidth") <= 390, mobile.evaluate(WIDER)
        mobile.screenshot(path=str(ARTIFACTS / "robots-phone.png"), full_page=True)
        mobile.mouse.wheel(0, 10000)
        mobile.wait_for_timeout(300)
        in_view(mobile, estop)

        # the controller goes away: the page says offline
        service.close()
        page.wait_for_selector(f"{card}[data-online=false]", timeout=30_000)
        page.wait_for_selector(f"{card} figure.camera[data-state=offline]", timeout=30_000)
        assert page.inner_text(f"{card} .badge.online") == "offline"
        assert page.is_enabled(estop)
        page.click(estop)  # still pressable; the failure says to stop it at the robot
        page.wait_for_selector("#estop-msg.failed:has-text('E-STOP of sim-1 FAILED')")
        page.mouse.wheel(0, -20000)
        page.wait_for_timeout(200)
        page.screenshot(path=str(ARTIFACTS / "robots-desk-offline.png"), full_page=True)
        assert not errors, errors
        assert not phone_errors, phone_errors
        phone.close()
        context.close()
    finally:
        service.close()

    # a demonstrator gets the 403 page, and the API refuses too
    demo = people["demonstrator"]
    context = browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, demo, "/upload.html")
    resp = page.goto(f"{live_server}/robots.html")
    assert resp.status == 403 and "This page is for admins" in page.inner_text("main")
    assert httpx.get(f"{live_server}/api/robots", headers=demo.headers).status_code == 403
    context.close()


def train_tiny_policy(api, admin) -> None:
    """A dataset and an 8-step policy through the API, as tests/service/test_datasets_policies.py does."""
    params = {
        "dataset_id": build_push_dataset(api, admin),
        "model": "paper",
        "steps": 8,
        "batch_size": 4,
        "checkpoint_every": 4,
        "eval_every": 4,
        "fraction": 0.99,  # (ranks are random: 0.99 keeps both training demos) the results page shows it
    }
    r = api.post("/api/jobs", headers=admin.headers, json={"kind": "train_policy", "params": params})
    assert r.status_code == 201, r.text
    job = wait_job(api, admin, r.json()["id"])
    assert job["status"] == "succeeded" and job["result"]["version"] == 1, job["error"]


@pytest.mark.slow
def test_a_deployment_launched_from_the_page_runs_and_its_episode_is_marked(
    browser, live_server, people, processed_demo, celery_worker, tmp_path
):
    ARTIFACTS.mkdir(exist_ok=True)
    admin = people["admin"]
    api = httpx.Client(base_url=live_server, timeout=30)
    for scene in ("kitchen", "kitchen", "garage"):
        accept_demo(api, processed_demo, people["annotator"], scene)
    train_tiny_policy(api, admin)
    service = robot_service(tmp_path / "robot", TOKEN)
    url = next(service)
    try:
        context = browser.new_context(**DESK)
        page = context.new_page()
        errors = watch(page)
        login(page, live_server, admin, "/robots.html")
        register(page, url)
        page.wait_for_selector(".robot[data-online=true]")
        rid = httpx.get(f"{live_server}/api/robots", headers=admin.headers).json()[0]["id"]
        page.click(f".robot[data-robot='{rid}'] button[data-cmd=arm]")
        page.wait_for_selector(f".robot[data-robot='{rid}'][data-armed=true]")

        page.focus("#deploy select[name=policy_version]")  # the list is fetched again on focus
        page.select_option("#deploy select[name=policy_version]", "1")
        page.select_option("#deploy select[name=robot_id]", str(rid))
        page.fill("#deploy input[name=episodes]", "1")
        page.fill("#deploy input[name=max_steps]", "4")
        page.fill("#deploy input[name=step_length_m]", "0.01")
        page.fill("#deploy input[name=min_step_norm]", "0.05")
        page.select_option("#deploy select[name=test_crops]", "5")
        page.click("#deploy summary")
        page.fill("#deploy input[name=registry_url]", live_server)  # where the robot fetches the policy
        # an ensemble: the page checks the versions, the API that they are others of the same dataset
        page.fill("#deploy input[name=ensemble_with]", "v2, two")
        page.click("#deploy-send")
        page.wait_for_selector("#deploy-error:has-text('Ensemble with: policy versions')")
        page.fill("#deploy input[name=ensemble_with]", "v1")
        page.click("#deploy-send")
        page.wait_for_selector("#deploy-error:has-text('Refused, check the fields')")
        assert "other policy versions" in page.inner_text("#deploy-error")
        page.fill("#deploy input[name=ensemble_with]", "")
        page.click("#deploy-send")
        page.wait_for_selector("#deploy-error:has-text('launched')")
        job_id = int(page.inner_text("#deploy-error").split("#")[1].split()[0])
        job = httpx.get(f"{live_server}/api/jobs/{job_id}", headers=admin.headers).json()
        assert job["params"]["episodes"] == 1 and job["params"]["max_steps"] == 4
        assert job["params"]["step_length_m"] == 0.01 and job["params"]["split"] == "heldout"
        assert job["params"]["min_step_norm"] == 0.05 and job["params"]["ensemble_with"] == []
        assert job["params"]["test_crops"] == 5
        card = f".deploy-job[data-job='{job_id}']"
        page.wait_for_selector(f"{card}[data-status=succeeded]", timeout=300_000)
        row = page.locator(f"{card} tr[data-episode]")
        row.wait_for()
        eps = httpx.get(f"{live_server}/api/jobs/{job_id}/episodes", headers=admin.headers).json()
        assert len(eps["items"]) == 1 and page.locator(f"{card} tr[data-episode]").count() == 1
        ep = eps["items"][0]
        assert ep["outcome"] in row.locator("td.outcome").inner_text()
        # four steps from the start never reach the object: the simulator says how it failed
        assert ep["failure_mode"] in ("never near the object", "passed beside the object"), ep
        assert ep["failure_mode"] in row.locator("td.outcome .failure-mode").inner_text()
        assert row.locator("td.steps").inner_text() == str(ep["steps"])
        assert "Wilson 95 %" in page.inner_text(f"{card} .rate") or not eps["judged"]

        # the episode's video
        row.locator("button.video-btn").click()
        video = page.locator(f"{card} tr.video-row video")
        video.wait_for()
        assert video.get_attribute("src") == f"/api/evaluation-episodes/{ep['id']}/files/video.mp4"
        r = httpx.get(f"{live_server}{video.get_attribute('src')}", headers=admin.headers)
        assert r.status_code == 200 and len(r.content) > 1000

        # the operator's verdict: a failure needs its reason
        row.locator("button.mark-failure").click()
        page.wait_for_selector(f"{card} .mark-msg:has-text('Say why it failed first')")
        row.locator("input.reason").fill("pushed the can off the table")
        row.locator("button.mark-failure").click()
        page.wait_for_selector(f"{card} .mark-msg:has-text('marked a failure')")
        page.wait_for_selector(f"{card} tr[data-episode][data-success=false] td.note:has-text('off the table')")
        page.wait_for_selector(f"{card} .rate[data-judged='1'][data-successes='0']")
        assert "pushed the can off the table" in row.locator("td.note").inner_text()
        assert "0/1 judged successes" in page.inner_text(f"{card} .rate")
        assert re.search(r"reached [01]/1 \(", page.inner_text(f"{card} .rate"))  # the simulator judged it
        got = httpx.get(f"{live_server}/api/jobs/{job_id}/episodes", headers=admin.headers).json()
        assert got["successes"] == 0 and got["judged"] == 1
        assert got["items"][0]["operator_note"] == "pushed the can off the table"
        page.mouse.wheel(0, -20000)  # the sticky e-stop bar at the top in the full-page picture
        page.wait_for_timeout(500)
        page.screenshot(path=str(ARTIFACTS / "robots-deployment-desk.png"), full_page=True)
        row.locator("input.reason").fill("")
        row.locator("button.mark-success").click()
        page.wait_for_selector(f"{card} .rate[data-judged='1'][data-successes='1']")
        got = httpx.get(f"{live_server}/api/jobs/{job_id}/episodes", headers=admin.headers).json()
        assert got["successes"] == 1 and got["success_rate"] == 1.0 and got["items"][0]["success"] is True
        assert page.locator(f"{card} svg.rate-bar line.whisker").count() == 3

        # the results page has it as a row: the simulator judged the partial success of every episode
        results = httpx.get(f"{live_server}/api/evaluations?task=push", headers=admin.headers).json()["items"]
        assert [r["job_id"] for r in results] == [job_id] and results[0]["successes"] == 1
        assert results[0]["milestone"]["name"] == "reached" and results[0]["milestone"]["judged"] == 1
        assert results[0]["policy"]["version"] == 1 and results[0]["policy"]["bc_mse"] > 0
        got = results[0]["policy"]
        assert got["steps"] == 8 and got["fraction"] == 0.99 and got["augmentations"] == list(PAPER_AUGMENTATIONS)
        page.goto(f"{live_server}/results.html")
        page.wait_for_selector(f"#results tr[data-job='{job_id}'] td.success[data-count='1'][data-n='1']")
        page.goto(f"{live_server}/robots.html")
        page.wait_for_selector(f"{card} tr[data-episode]")

        phone = browser.new_context(**PHONE)
        mobile = phone.new_page()
        phone_errors = watch(mobile)
        login(mobile, live_server, admin, "/robots.html")
        mobile.wait_for_selector(f"{card} tr[data-episode]")
        assert mobile.evaluate("document.documentElement.scrollWidth") <= 390, mobile.evaluate(WIDER)
        mobile.screenshot(path=str(ARTIFACTS / "robots-deployment-phone.png"), full_page=True)
        assert not errors, errors
        assert not phone_errors, phone_errors
        phone.close()
        context.close()
    finally:
        service.close()
