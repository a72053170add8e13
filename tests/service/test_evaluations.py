"""GET /api/evaluations: the paper's table from what was deployed — per deployment job, its policy's
recipe and offline BC-MSE beside closed-loop success and the simulator's partial success with
Wilson 95 % intervals, counted from the episodes in PostgreSQL; an operator's mark changes the
counts; a task filter; a real robot's deployment has no partial success; admins only."""

from __future__ import annotations

import pytest

from core.evaluation import wilson_interval
from tests.helpers import record_deployment


def test_the_results_table_counts_each_deployments_episodes(client, people):
    admin = people["admin"]
    naive = record_deployment(
        version=1, fraction=0.1, successes=[False, False, True, False], milestones=[True, False, True, True]
    )
    aug = record_deployment(
        version=2,
        augmentations=("crop", "jitter"),
        bc_mse=0.04,
        successes=[True, True, False, True, True],
        milestones=[True, True, True, True, True],
    )
    record_deployment(
        version=3,
        model="spatial",
        augmentations=["rotate"],
        fraction=1.0,
        bc_mse=0.03,
        random_bc_mse=0.6,
        successes=[True, False],
        milestones=[True, False],
        task="stack",
    )
    real = record_deployment(  # the same policy v2, now on a real arm
        version=2,
        successes=[True, None, False],
        milestones=None,
        robot="lab-xarm",
        driver="xarm7",
    )

    r = client.get("/api/evaluations?task=push", headers=admin.headers)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["milestones"] == {"push": "reached", "stack": "grasped"}
    rows = {row["job_id"]: row for row in body["items"]}
    assert list(rows) == [naive, aug, real]  # the stack deployment is filtered out

    n = rows[naive]
    assert (n["episodes"], n["judged"], n["successes"]) == (4, 4, 1)
    assert n["ci95"] == list(wilson_interval(1, 4))
    assert n["milestone"] == {
        "name": "reached",
        "count": 3,
        "judged": 4,
        "rate": 0.75,
        "ci95": list(wilson_interval(3, 4)),
    }
    assert n["policy"]["augmentations"] == [] and n["policy"]["fraction"] == 0.1 and n["policy"]["model"] == "paper"
    assert abs(n["policy"]["random_ratio"] - 0.5 / 0.02) < 1e-9
    assert n["robot"]["driver"] == "sim" and n["split"] == "heldout" and n["outcomes"] == {"max_steps": 3, "success": 1}
    # how each failed, from the simulator's milestones: reached but short of the target, or never near
    assert n["failure_modes"] == {
        "pushed it short of the target or off line": 2,
        "never near the object": 1,
        "success": 1,
    }

    a = rows[aug]
    assert (a["successes"], a["judged"], a["milestone"]["count"]) == (4, 5, 5)
    assert a["policy"]["augmentations"] == ["crop", "jitter"] and a["policy"]["bc_mse_ci95"] == pytest.approx(
        [0.036, 0.044]
    )

    x = rows[real]  # a real robot: success is what the operator marked; no partial success
    assert (x["episodes"], x["judged"], x["successes"]) == (3, 2, 1) and x["milestone"] is None
    assert x["failure_modes"] == {"unjudged": 2, "success": 1}  # no privileged state on a real robot
    assert x["robot"] == {"id": x["robot"]["id"], "name": "lab-xarm", "driver": "xarm7"}

    # the operator marks the unjudged episode a success: the row counts it
    eps = client.get(f"/api/jobs/{real}/episodes", headers=admin.headers).json()["items"]
    unjudged = next(e for e in eps if e["success"] is None)
    assert (
        client.post(
            f"/api/evaluation-episodes/{unjudged['id']}/mark", headers=admin.headers, json={"success": True}
        ).status_code
        == 200
    )
    again = {row["job_id"]: row for row in client.get("/api/evaluations", headers=admin.headers).json()["items"]}
    assert (again[real]["judged"], again[real]["successes"]) == (3, 2)
    assert len(again) == 4 and again[naive]["task"] == "push"  # no filter: both tasks
    assert {row["task"] for row in again.values()} == {"push", "stack"}


def test_the_results_table_refuses_a_bad_task_and_non_admins(client, people):
    r = client.get("/api/evaluations?task=pour", headers=people["admin"].headers)
    assert r.status_code == 422 and "task must be one of push, stack, not 'pour'" in r.text
    for role in ("annotator", "demonstrator"):
        assert client.get("/api/evaluations", headers=people[role].headers).status_code == 403
    assert client.get("/api/evaluations").status_code == 401
    assert client.get("/api/evaluations", headers=people["admin"].headers).json()["items"] == []


def test_a_deleted_policy_keeps_its_rows(client, people, db):
    from server.models import Policy

    job = record_deployment(version=7, fraction=0.5, successes=[True], milestones=[True])
    db.query(Policy).filter_by(version=7).delete()
    db.commit()
    row = client.get("/api/evaluations", headers=people["admin"].headers).json()["items"][0]
    assert row["job_id"] == job and row["policy"] == {"version": 7, "deleted": True} and row["successes"] == 1
