"""Who may see and hold what, beyond the role matrix: a demonstrator never reads another's demo,
artifacts or timeline; an annotator never drives another annotator's 3D view; a review claim
expires, and nobody but its holder releases it; the label page refuses demonstrators."""

from datetime import timedelta

import httpx

from server.auth import create_user, issue_token
from server.models import Demo, Role, TokenKind, utcnow
from server.review import CLAIM_TTL


def test_a_demonstrator_never_reads_another_demonstrators_demo(client, people, processed_demo, db):
    theirs = processed_demo(owner="demonstrator")
    other = create_user(db, "demonstrator2", Role.demonstrator, "pw-other-demonstrator")
    headers = {"Authorization": f"Bearer {issue_token(db, other, TokenKind.api)[1]}"}
    db.commit()
    owner = people["demonstrator"].headers
    for path in (
        "",
        "/timeline",
        "/artifacts/trajectory.txt",
        "/artifacts/actions.csv",
        "/artifacts/frames.json",
        "/artifacts/frames/small/000000.jpg",
    ):
        assert client.get(f"/api/demos/{theirs.id}{path}", headers=owner).status_code == 200, path
        r = client.get(f"/api/demos/{theirs.id}{path}", headers=headers)
        assert r.status_code == 404, (path, r.status_code)  # not even whether it exists
    assert client.get("/api/demos", headers=headers).json()["total"] == 0


def test_an_annotator_cannot_use_another_annotators_3d_view(live_server, people, processed_demo, db):
    d = processed_demo(flags=[])
    a, admin = people["annotator"], people["admin"]
    other = create_user(db, "annotator2", Role.annotator, "pw-other-annotator")
    b = {"Authorization": f"Bearer {issue_token(db, other, TokenKind.api)[1]}"}
    db.commit()
    view = httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=a.headers).json()
    sid = view["id"]
    try:
        assert httpx.get(f"{live_server}/api/viewer/{sid}", headers=b).status_code == 404
        assert httpx.post(f"{live_server}/api/viewer/{sid}/select", headers=b, json={"frame": 2}).status_code == 404
        assert httpx.delete(f"{live_server}/api/viewer/{sid}", headers=b).status_code == 404
        assert httpx.get(f"{live_server}/api/viewer/{sid}", headers=a.headers).json()["selected"] is None
        assert httpx.get(f"{live_server}/api/viewer/{sid}", headers=admin.headers).status_code == 200
    finally:
        httpx.delete(f"{live_server}/api/viewer/{sid}", headers=a.headers)


def test_a_claim_expires_and_only_its_holder_releases_it(client, people, processed_demo, db):
    d = processed_demo(flags=[])
    a, b = people["annotator"], people["admin"]
    assert client.post("/api/review/next", headers=a.headers).json()["demo"]["id"] == d.id
    assert client.post("/api/review/next", headers=b.headers).json()["demo"] is None  # held by a
    assert client.post(f"/api/review/{d.id}/release", headers=b.headers).status_code == 409
    assert client.post(f"/api/review/{d.id}/claim", headers=b.headers).status_code == 409
    # a walks away: once the claim is older than CLAIM_TTL, the demo goes back to the queue
    db.get(Demo, d.id).claimed_at = utcnow() - CLAIM_TTL - timedelta(seconds=5)
    db.commit()
    got = client.post("/api/review/next", headers=b.headers).json()["demo"]
    assert got is not None and got["id"] == d.id and got["claimed_by_id"] == b.id
    r = client.post(f"/api/demos/{d.id}/reviews", headers=a.headers, json={"verdict": "accept"})
    assert r.status_code == 409  # a's expired claim does not let a judge over b's
    assert client.post(f"/api/demos/{d.id}/reviews", headers=b.headers, json={"verdict": "accept"}).status_code == 201


def test_the_label_page_refuses_demonstrators(live_server, people):
    cookie = httpx.post(
        f"{live_server}/api/auth/login",
        json={"username": people["demonstrator"].username, "password": people["demonstrator"].password},
    )
    page = httpx.get(f"{live_server}/label.html", cookies=cookie.cookies)
    assert page.status_code == 403
    cookie = httpx.post(
        f"{live_server}/api/auth/login",
        json={"username": people["annotator"].username, "password": people["annotator"].password},
    )
    assert httpx.get(f"{live_server}/label.html", cookies=cookie.cookies).status_code == 200
