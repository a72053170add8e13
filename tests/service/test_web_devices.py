"""The devices page in Chromium: a demonstrator calibrates their own device from a video of the
printed board (accepted, the lens shown), then a video without the board is refused with the reason
and the page still shows the calibration in use; phone and desktop screenshots are kept."""

import httpx
import numpy as np
import pytest

from tests.charuco_video import background, board_video, write_video
from tests.helpers import ARTIFACTS, DESK, PHONE, login

K = np.array([[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])


@pytest.mark.slow
def test_a_demonstrator_calibrates_their_device_and_a_bad_video_is_refused(
    browser, live_server, people, celery_worker, tmp_path
):
    admin, owner = people["admin"], people["demonstrator"]
    r = httpx.post(
        f"{live_server}/api/devices",
        headers=admin.headers,
        data={"name": "phone-grabber", "width": "640", "height": "480", "demonstrator": owner.username},
    )
    assert r.status_code == 201, r.text
    good = board_video(tmp_path / "board.mp4", K, np.array([-0.1, 0.02, 0, 0, 0]))
    desk = write_video(tmp_path / "desk.mp4", [background((640, 480))] * 45)

    context = browser.new_context(**PHONE)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, owner, then="/devices.html")
    card = page.locator("article.device-card[data-device=phone-grabber]")
    card.get_by_text("not calibrated").wait_for()
    card.locator("input[type=file]").set_input_files(str(good))
    card.get_by_role("button", name="Calibrate").click()
    card.locator(".calibration-status.ok").wait_for(timeout=120_000)
    assert card.locator(".calibration-status").inner_text().startswith("Accepted: OPENCV fx")
    card = page.locator("article.device-card[data-device=phone-grabber]")  # the list is redrawn
    lens = card.locator("dl.facts dd").first.inner_text()
    assert lens.startswith("OPENCV: fx") and "at 640×480" in lens, lens
    page.screenshot(path=str(ARTIFACTS / "devices-phone.png"), full_page=True)

    card.locator("input[type=file]").set_input_files(str(desk))
    card.get_by_role("button", name="Calibrate again").click()
    card.locator(".calibration-status.error").wait_for(timeout=120_000)
    refusal = card.locator(".calibration-status").inner_text()
    assert refusal.startswith("Calibration refused: the board was found in 0 of 45 frames"), refusal
    assert card.locator("dl.facts dd").first.inner_text() == lens  # the calibration in use is kept
    card.locator("details.attempts summary").click()
    card.locator("ol.attempt-list li .badge.calibration-refused").wait_for()
    assert [b.inner_text() for b in card.locator("ol.attempt-list li .badge").all()] == ["refused", "accepted"]
    assert not errors, errors
    context.close()

    context = browser.new_context(**DESK)
    page = context.new_page()
    login(page, live_server, people["annotator"], then="/devices.html")
    card = page.locator("article.device-card[data-device=phone-grabber]")
    card.get_by_text(f"Only an admin or {owner.username} may calibrate it.").wait_for()
    assert card.locator("input[type=file]").count() == 0
    page.screenshot(path=str(ARTIFACTS / "devices-desktop.png"), full_page=True)
    context.close()
