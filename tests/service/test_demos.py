"""Demo listing (scoped by role, filtered, paginated) and verdicts with an audit trail."""

import pytest

from server.models import Demo, DemoStatus, Task


@pytest.fixture
def demos(db, people):
    rows = []
    for i in range(7):
        owner = people["demonstrator"] if i < 5 else people["annotator"]
        rows.append(
            Demo(
                owner_id=owner.id,
                task=Task.push if i % 2 else Task.stack,
                scene=f"kitchen-{i}",
                status=DemoStatus.needs_review if i < 4 else DemoStatus.processing,
            )
        )
    db.add_all(rows)
    db.commit()
    return rows


def test_demonstrators_see_only_their_own(client, people, demos):
    d = people["demonstrator"]
    page = client.get("/api/demos", headers=d.headers).json()
    assert page["total"] == 5 and {x["owner_id"] for x in page["items"]} == {d.id}
    foreign = next(x for x in demos if x.owner_id != d.id)
    assert client.get(f"/api/demos/{foreign.id}", headers=d.headers).status_code == 404
    own = next(x for x in demos if x.owner_id == d.id)
    body = client.get(f"/api/demos/{own.id}", headers=d.headers).json()
    assert body["id"] == own.id and body["stages"] == []


def test_filters_sort_and_pagination(client, people, demos):
    a = people["annotator"].headers
    assert client.get("/api/demos", headers=a).json()["total"] == 7
    page = client.get("/api/demos?status=needs_review&task=stack", headers=a).json()
    assert page["total"] == 2 and all(x["task"] == "stack" and x["status"] == "needs_review" for x in page["items"])
    ids = [x["id"] for x in client.get("/api/demos?sort=id&order=asc&limit=3&offset=2", headers=a).json()["items"]]
    assert ids == sorted(x.id for x in demos)[2:5]


def test_review_accept_discard_undo_and_audit(client, people, demos):
    ann, admin = people["annotator"], people["admin"]
    demo = demos[0]
    r = client.post(f"/api/demos/{demo.id}/reviews", json={"verdict": "discard"}, headers=ann.headers)
    assert r.status_code == 422 and "reason" in r.json()["detail"]
    r = client.post(
        f"/api/demos/{demo.id}/reviews", json={"verdict": "discard", "reason": "wrong_scale"}, headers=ann.headers
    )
    assert r.status_code == 201
    assert client.get(f"/api/demos/{demo.id}", headers=ann.headers).json()["status"] == "discarded"
    # an admin overrides; the annotator cannot undo the admin's verdict
    client.post(f"/api/demos/{demo.id}/reviews", json={"verdict": "accept"}, headers=admin.headers)
    assert client.post(f"/api/demos/{demo.id}/reviews/undo", headers=ann.headers).status_code == 409
    assert client.post(f"/api/demos/{demo.id}/reviews/undo", headers=admin.headers).status_code == 200
    assert client.get(f"/api/demos/{demo.id}", headers=ann.headers).json()["status"] == "discarded"
    trail = client.get(f"/api/demos/{demo.id}/reviews", headers=ann.headers).json()
    assert [(t["verdict"], t["reviewer_id"], t["undone_at"] is None) for t in trail] == [
        ("discard", ann.id, True),
        ("accept", admin.id, False),
    ]
    # a demo still processing cannot be reviewed
    busy = demos[5]
    r = client.post(f"/api/demos/{busy.id}/reviews", json={"verdict": "accept"}, headers=ann.headers)
    assert r.status_code == 409 and "processing" in r.json()["detail"]
