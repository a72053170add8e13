"""Review through the API: the queue (flagged first, one annotator per demo, even when two ask at
once), verdicts with reasons, undo and the audit trail, statistics, the demo timeline, and the 3D
viewer's session and websocket relay."""

import asyncio
import threading

import httpx
import numpy as np
import pytest
import websockets

from workers.trajectory import read_actions

FLAG = [{"flag": "step_outliers", "reason": "1 step jumps", "frames": [3]}]


def test_the_queue_serves_flagged_first_and_never_twice(client, people, processed_demo, db):
    plain = processed_demo(flags=[])
    flagged = processed_demo(flags=FLAG)
    a, b = people["annotator"], people["admin"]
    first = client.post("/api/review/next", headers=a.headers).json()
    assert first["demo"]["id"] == flagged.id and first["queue"]["needs_review"] == 2
    # asking again returns the one already held, not a second demo
    assert client.post("/api/review/next", headers=a.headers).json()["demo"]["id"] == flagged.id
    second = client.post("/api/review/next", headers=b.headers).json()
    assert second["demo"]["id"] == plain.id
    assert client.post("/api/review/next", headers=b.headers, json={"skip": [plain.id]}).json()["demo"] is None
    # someone else's demo cannot be judged or claimed while they hold it
    r = client.post(f"/api/demos/{flagged.id}/reviews", headers=b.headers, json={"verdict": "accept"})
    assert r.status_code == 409 and "annotator1" in r.json()["detail"]
    assert client.post(f"/api/review/{flagged.id}/claim", headers=b.headers).status_code == 409
    # released, it goes back to the queue
    assert client.post(f"/api/review/{flagged.id}/release", headers=a.headers).status_code == 204
    assert client.post(f"/api/review/{flagged.id}/claim", headers=b.headers).json()["claimed_by_id"] == b.id


def test_two_annotators_asking_at_once_never_get_the_same_demo(live_server, people, processed_demo, db):
    from server.auth import create_user, issue_token
    from server.models import Role, TokenKind

    demos = [processed_demo(flags=FLAG if i % 3 == 0 else []) for i in range(12)]
    tokens = []
    for k in range(4):
        u = create_user(db, f"annotator-{k}", Role.annotator, "pw-annotator-x")
        tokens.append(issue_token(db, u, TokenKind.api)[1])
    db.commit()
    got: dict[int, list[int]] = {k: [] for k in range(4)}
    errors: list[str] = []  # threads report here: an assert inside a thread would only print
    barrier = threading.Barrier(4, timeout=30)  # a stuck request breaks the barrier, not the suite

    def work(k: int) -> None:
        h = {"Authorization": f"Bearer {tokens[k]}"}
        try:
            with httpx.Client(base_url=live_server, headers=h, timeout=30) as c:
                for _ in range(3):
                    barrier.wait()
                    d = c.post("/api/review/next").json()["demo"]
                    if d is None:
                        return
                    got[k].append(d["id"])
                    # the verdict frees the annotator to take another
                    r = c.post(f"/api/demos/{d['id']}/reviews", json={"verdict": "accept"})
                    if r.status_code != 201:
                        errors.append(f"annotator {k}: verdict on {d['id']} gave {r.status_code} {r.text}")
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(f"annotator {k}: {type(e).__name__}: {e}")
            barrier.abort()

    threads = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not any(t.is_alive() for t in threads), "an annotator's requests never finished"
    assert errors == []
    taken = [i for ids in got.values() for i in ids]
    assert len(taken) == len(set(taken)) == 12, got
    assert set(taken) == {d.id for d in demos}


def test_verdicts_reasons_undo_audit_and_stats(client, people, processed_demo):
    a, admin, owner = people["annotator"], people["admin"], people["demonstrator"]
    d1, d2 = processed_demo(flags=FLAG), processed_demo(flags=[])
    reasons = client.get("/api/review/reasons", headers=a.headers).json()
    assert "trajectory_jumps" in reasons
    client.post("/api/review/next", headers=a.headers)
    r = client.post(f"/api/demos/{d1.id}/reviews", headers=a.headers, json={"verdict": "discard"})
    assert r.status_code == 422 and "reason" in r.json()["detail"]
    r = client.post(
        f"/api/demos/{d1.id}/reviews", headers=a.headers, json={"verdict": "discard", "reason": "no_such_reason"}
    )
    assert r.status_code == 422
    r = client.post(
        f"/api/demos/{d1.id}/reviews",
        headers=a.headers,
        json={"verdict": "discard", "reason": "trajectory_jumps", "comment": "slips at frame 3"},
    )
    assert r.status_code == 201, r.text
    review = r.json()
    assert review["flags"] == ["step_outliers"] and review["seconds"] is not None
    # the demonstrator sees the verdict and its reason on their demo
    mine = client.get(f"/api/demos/{d1.id}", headers=owner.headers).json()
    assert mine["status"] == "discarded" and mine["verdict"]["reason"] == "trajectory_jumps"
    assert mine["claimed_by_id"] is None
    # undo returns it to review, in the undoer's hands; the audit keeps both
    assert client.post(f"/api/demos/{d1.id}/reviews/undo", headers=admin.headers).status_code == 409
    assert client.post(f"/api/demos/{d1.id}/reviews/undo", headers=a.headers).status_code == 200
    assert client.get(f"/api/demos/{d1.id}", headers=a.headers).json()["status"] == "needs_review"
    client.post(f"/api/demos/{d1.id}/reviews", headers=a.headers, json={"verdict": "accept", "seconds": 12.5})
    client.post(
        f"/api/demos/{d2.id}/reviews",
        headers=admin.headers,
        json={"verdict": "discard", "reason": "other", "comment": "wrong room"},
    )
    audit = client.get("/api/review/audit", headers=admin.headers).json()
    assert audit["total"] == 3
    assert [(e["demo_id"], e["verdict"], e["reviewer"], e["undone_at"] is not None) for e in audit["items"]] == [
        (d2.id, "discard", "admin1", False),
        (d1.id, "accept", "annotator1", False),
        (d1.id, "discard", "annotator1", True),
    ]
    stats = client.get("/api/review/stats", headers=admin.headers).json()
    assert stats["overall"]["reviews"] == 2 and stats["overall"]["discard_rate"] == 0.5
    assert stats["by_flag"]["step_outliers"]["discard_rate"] == 0.0
    assert stats["by_flag"]["(no flag)"]["discard_rate"] == 1.0
    per = {p["username"]: p for p in stats["by_reviewer"]}
    assert per["annotator1"]["reviews"] == 1 and per["annotator1"]["discarded"] == 0  # the undone one does not count
    assert per["admin1"]["discard_rate"] == 1.0 and per["annotator1"]["median_seconds"] == 12.5
    assert stats["by_reason"] == {"other": 1}
    assert client.get("/api/review/stats", headers=a.headers).status_code == 403


def test_the_list_filters_sorts_and_pages(client, people, processed_demo):
    ds = [processed_demo(flags=FLAG if i < 2 else [], scene=f"room{i % 2}") for i in range(5)]
    a = people["annotator"]
    page = client.get("/api/demos", headers=a.headers, params={"flagged": True}).json()
    assert page["total"] == 2 and {d["id"] for d in page["items"]} == {ds[0].id, ds[1].id}
    assert client.get("/api/demos", headers=a.headers, params={"flag": "step_outliers"}).json()["total"] == 2
    assert client.get("/api/demos", headers=a.headers, params={"flag": "dark_frames"}).json()["total"] == 0
    page = client.get("/api/demos", headers=a.headers, params={"scene": "room1", "limit": 1, "offset": 1}).json()
    assert page["total"] == 2 and len(page["items"]) == 1 and page["items"][0]["scene"] == "room1"
    by_flags = client.get("/api/demos", headers=a.headers, params={"sort": "flags", "order": "desc"}).json()
    assert [d["flag_count"] for d in by_flags["items"]] == [1, 1, 0, 0, 0]
    assert by_flags["items"][0]["owner"] == people["demonstrator"].username
    assert client.get("/api/demos", headers=a.headers, params={"flag": "x'; drop"}).status_code == 422


def test_the_timeline_carries_poses_actions_and_flags(client, people, processed_demo, processed_episode):
    d = processed_demo(flags=FLAG)
    tl = client.get(f"/api/demos/{d.id}/timeline", headers=people["annotator"].headers).json()
    rows = read_actions(processed_episode / "actions.csv")
    assert len(tl["frames"]) == len(list((processed_episode / "frames" / "full").glob("*.jpg")))
    with_action = [f for f in tl["frames"] if "action" in f]
    assert len(with_action) == len(rows)
    for f, row in zip(with_action, rows, strict=True):
        assert np.allclose(f["action"]["dx"], [float(row["dx"]), float(row["dy"]), float(row["dz"])])
    assert tl["width"] == 320 and tl["height"] == 240
    # the action at t is R_t^T (c_{t+1} - c_t) / scale
    f0, f1 = tl["frames"][0], tl["frames"][1]
    dx = np.array(f0["R"]).T @ (np.array(f1["c"]) - np.array(f0["c"])) / tl["scale"]
    assert np.allclose(dx, f0["action"]["dx"], atol=1e-4)
    assert tl["frames"][3]["flags"] == ["step_outliers"]
    empty = client.post(
        "/api/demos",
        headers=people["demonstrator"].headers,
        files={"file": ("x.mp4", b"nope", "video/mp4")},
        data={"task": "push"},
    )
    rejected = empty.json()["detail"].split("rejected demo ")[1].rstrip(")")
    assert client.get(f"/api/demos/{rejected}/timeline", headers=people["annotator"].headers).status_code == 404


def _cookie(client_or_url, person) -> str:
    r = httpx.post(f"{client_or_url}/api/auth/login", json={"username": person.username, "password": person.password})
    return r.cookies["demoat_session"]


def test_the_3d_view_serves_each_page_its_own_scene_behind_auth(live_server, people, processed_demo, processed_episode):
    d = processed_demo(flags=FLAG)
    a, admin, owner = people["annotator"], people["admin"], people["demonstrator"]
    r = httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=a.headers)
    assert r.status_code == 201, r.text
    view = r.json()
    registered = sum(
        1
        for f in httpx.get(f"{live_server}/api/demos/{d.id}/timeline", headers=a.headers).json()["frames"]
        if f["registered"]
    )
    assert view["frustums"] == registered and view["points"] > 100 and view["clients"] == 0
    other = httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=admin.headers).json()
    assert other["id"] != view["id"]
    assert httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=owner.headers).status_code == 403
    assert httpx.get(f"{live_server}/api/viewer/{view['id']}", headers=admin.headers).status_code == 200
    page = httpx.get(f"{live_server}{view['url']}", cookies={"demoat_session": _cookie(live_server, a)})
    assert page.status_code == 200 and b"<html" in page.content[:2000].lower()
    assert httpx.get(f"{live_server}{view['url']}").status_code == 401

    ws_url = live_server.replace("http://", "ws://") + view["url"].rstrip("/")
    import viser

    async def talk(cookie: str | None, origin: str | None = None) -> int:
        headers = {"Cookie": f"demoat_session={cookie}"} if cookie else {}
        async with websockets.connect(
            ws_url, additional_headers=headers, origin=origin, subprotocols=[f"viser-v{viser.__version__}"]
        ) as ws:
            n = 0
            while True:
                try:
                    n += len(await asyncio.wait_for(ws.recv(), timeout=2.0))
                except TimeoutError:
                    return n

    # the scene (a JPEG thumbnail per frustum and the points) arrives through the relay
    assert asyncio.run(talk(_cookie(live_server, a))) > 1000 * registered
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(talk(None))
    with pytest.raises(websockets.exceptions.InvalidStatus):  # another site's page, with our cookie
        asyncio.run(talk(_cookie(live_server, a), origin="http://evil.example"))
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(talk(_cookie(live_server, owner)))
    # scrubber → 3D: the page's selection is the session's
    s = httpx.post(f"{live_server}/api/viewer/{view['id']}/select", headers=a.headers, json={"frame": 4}).json()
    assert s["selected"] == 4 and s["selected_by"] == "page"
    assert httpx.get(f"{live_server}/api/viewer/{other['id']}", headers=admin.headers).json()["selected"] is None
    assert httpx.delete(f"{live_server}/api/viewer/{view['id']}", headers=a.headers).status_code == 204
    assert httpx.get(f"{live_server}/api/viewer/{view['id']}", headers=a.headers).status_code == 404
