"""An evaluation episode in the demos' 3D view, on the robots page in a real browser (Chromium with
WebGL): a deployment job's episode — recorded by the robot's own EpisodeRecorder, stored as the
deployment job stores it — opens from its row with "3D": the measured tool path with a frustum per
control step carrying that step's camera picture, the step the safety layer clipped in red; the
video beside it follows the view and the other way round; admins only; closing the row closes the
view."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from tests.helpers import ARTIFACTS, DESK, login, wait_for

STEPS, RATE = 12, 10.0
CLIPPED = 5


def picture(k: int) -> np.ndarray:
    """Step k's camera frame: one flat colour per step, so a thumbnail tells its step."""
    img = np.zeros((48, 64, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 20 * k, 255 - 20 * k, 128
    return img


def stored_episode(tmp_path, admin_id: int) -> tuple[int, int]:
    """A finished deploy_policy job with one episode: the tool moves along x then turns up."""
    from robot.recording import FILES, EpisodeRecorder
    from server.db import session_scope
    from server.models import EvaluationEpisode, Job, JobKind, JobStatus, Task, utcnow
    from server.settings import get_settings
    from server.storage import get_blob_store

    rec = EpisodeRecorder(tmp_path / "episode", fps=RATE)
    for k in range(STEPS):
        a = 0.08 * k
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        c = np.array([0.02 * k, -0.01 * max(0, k - 6), 0.5])
        rec.frame(picture(k))
        record = {"step": k, "t": k / RATE, "pose": {"R": R, "c": c}, "clipped": ["dx"] if k == CLIPPED else []}
        rec.step(record, pose=(R, c), stamp=k / RATE)
    rec.finish({"outcome": "max_steps", "steps": STEPS}, [{"kind": "clip", "step": CLIPPED}])
    store = get_blob_store(get_settings().storage_dir)
    with session_scope() as s:
        job = Job(
            kind=JobKind.deploy_policy,
            status=JobStatus.succeeded,
            progress=1.0,
            params={"policy_version": 1, "robot_id": 1, "episodes": 1, "split": "heldout", "rate_hz": RATE},
            launched_by_id=admin_id,
            finished_at=utcnow(),
        )
        s.add(job)
        s.flush()
        key = f"evaluations/job{job.id}/0000"
        for name in FILES:
            store.put(f"{key}/{name}", (tmp_path / "episode" / name).read_bytes())
        ep = EvaluationEpisode(
            job_id=job.id,
            task=Task.push,
            split="heldout",
            seed=7000,
            index=0,
            outcome="max_steps",
            steps=STEPS,
            key=key,
        )
        s.add(ep)
        s.flush()
        return job.id, ep.id


@pytest.mark.slow
def test_an_admin_opens_an_episode_in_3d_from_its_row_and_the_video_follows(
    webgl_browser, live_server, people, tmp_path
):
    from server.viewer import FLAGGED, registry

    admin, annotator = people["admin"], people["annotator"]
    job_id, ep_id = stored_episode(tmp_path, admin.id)
    assert (
        httpx.post(f"{live_server}/api/evaluation-episodes/{ep_id}/viewer", headers=annotator.headers).status_code
        == 403
    )
    assert httpx.post(f"{live_server}/api/evaluation-episodes/999999/viewer", headers=admin.headers).status_code == 404

    context = webgl_browser.new_context(**DESK)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server, admin, "/robots.html")
    row = page.locator(f".deploy-job[data-job='{job_id}'] tr[data-episode='{ep_id}']")
    row.wait_for()  # the newest deployment's episodes are open
    row.locator("button.view3d-btn").click()
    box = page.locator(f"tr.view3d-row[data-view3d='{ep_id}'] .view3d")
    page.wait_for_selector(f"tr.view3d-row[data-view3d='{ep_id}'] .view3d[data-state=connected]", timeout=60_000)
    assert box.get_attribute("data-frustums") == str(STEPS)
    sid = box.get_attribute("data-sid")
    session = registry.get(sid)
    assert session is not None and session.clients() == 1 and session.episode_id == ep_id
    assert session.demo_id is None and session.role == "admin"

    # the scene: a frustum per step, the clipped one red, each carrying its step's picture
    assert sorted(session.frustums) == list(range(STEPS))
    assert session.colours[CLIPPED] == FLAGGED and FLAGGED not in [session.colours[k] for k in (0, 4, 6, 11)]
    frustum = session.frustums[7]
    np.testing.assert_allclose(frustum.position, [0.14, -0.01, 0.5], atol=1e-6)
    from server.evaluations import episode_timeline
    from server.settings import get_settings
    from server.storage import get_blob_store

    _, thumbs = episode_timeline(get_blob_store(get_settings().storage_dir), f"evaluations/job{job_id}/0000", 96)
    for k in (0, 7, 11):  # frame k of the video is step k's picture (H.264 shifts colours a little)
        assert np.abs(thumbs[f"{k:05d}"].reshape(-1, 3).mean(0) - picture(k)[0, 0]).max() < 12, k

    # the view and its API are the admins': an annotator does not even learn that it exists
    got = httpx.get(f"{live_server}/api/viewer/{sid}", headers=admin.headers)
    assert got.status_code == 200 and got.json()["episode_id"] == ep_id and got.json()["demo_id"] is None
    assert httpx.get(f"{live_server}/api/viewer/{sid}", headers=annotator.headers).status_code == 404

    # video → view: the video's step is the view's selected frustum
    video = page.locator(f"tr.view3d-row[data-view3d='{ep_id}'] video")
    video.evaluate("(v) => { v.currentTime = 0.75; }")
    wait_for(lambda: session.selected == 7 and session.selected_by == "page", timeout=20, what="step 7 in the view")
    # view → video: a frustum picked in the view (its click handler calls select; the click itself is
    # tested on the demo page, tests/service/test_web_review.py) seeks the video to that step
    session.select(3, "viewer")
    page.wait_for_selector(f"tr.view3d-row[data-view3d='{ep_id}'] .view3d[data-step='3']", timeout=20_000)
    wait_for(lambda: abs(video.evaluate("(v) => v.currentTime") - 0.35) < 0.06, timeout=10, what="the video at step 3")
    assert "step 3" in page.inner_text(f"tr.view3d-row[data-view3d='{ep_id}'] .view3d-info")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "robots-episode-3d.png"), full_page=True)

    # the row closes the view
    row.locator("button.view3d-btn").click()
    page.locator("tr.view3d-row").wait_for(state="detached")
    wait_for(lambda: registry.get(sid) is None, timeout=10, what="the view to close")
    assert not errors, errors
    context.close()


def test_an_episode_without_a_record_has_no_3d_view(client, people):
    from server.db import session_scope
    from server.models import EvaluationEpisode, Task

    with session_scope() as s:
        ep = EvaluationEpisode(task=Task.push, index=0, outcome="failed", steps=0, key="evaluations/job1/0000")
        s.add(ep)
        s.flush()
        ep_id = ep.id
    r = client.post(f"/api/evaluation-episodes/{ep_id}/viewer", headers=people["admin"].headers)
    assert r.status_code == 409 and r.json()["detail"] == f"Episode {ep_id}: this episode has no recorded steps to show"
