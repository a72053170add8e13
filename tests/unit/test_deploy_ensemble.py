"""A deployment's ``ensemble_with``: which other policy versions may act with the deployed one."""

from __future__ import annotations

import pytest

from server.evaluations import DeploymentError, check_deploy_params, check_ensemble
from server.models import ModelStatus, Policy, Task


def policy(version: int, dataset_id: int | None = 1, task: Task = Task.push, status=ModelStatus.trained) -> Policy:
    return Policy(version=version, task=task, dataset_id=dataset_id, status=status, model="spatial", key=f"v{version}")


def test_ensemble_params_are_checked():
    base = {"policy_version": 3, "robot_id": 1}
    assert check_deploy_params(base)["ensemble_with"] == []
    assert check_deploy_params({**base, "ensemble_with": [4, 5]})["ensemble_with"] == [4, 5]
    assert check_deploy_params({**base, "ensemble_with": None})["ensemble_with"] == []
    first = check_deploy_params(base)["ensemble_with"]
    first.append(9)  # each job has its own list: the defaults stay empty
    assert check_deploy_params(base)["ensemble_with"] == []
    with pytest.raises(DeploymentError, match="needs policy_version"):
        check_deploy_params({**base, "policy_version": 2**70})  # no database key holds it: a 422, not a 500
    for bad, words in (
        ("4", "list of policy versions"),
        ([4, True], "list of policy versions"),
        ([4, 4], "each once"),
        ([2**40], "list of policy versions"),
        ([3, 4], "other policy versions"),
        (list(range(10, 18)), "at most 8"),
    ):
        with pytest.raises(DeploymentError, match=words):
            check_deploy_params({**base, "ensemble_with": bad})


def test_members_must_share_the_dataset_and_task_and_be_usable():
    v3 = policy(3)
    check_ensemble(v3, [policy(4), policy(5)], [4, 5])  # one dataset, one task: fine
    for member, words in (
        (None, "no policy version 4"),
        (policy(4, dataset_id=2), "another dataset"),
        (policy(4, dataset_id=None), "dataset of v4 was deleted"),
        (policy(4, task=Task.stack), "does stack"),
        (policy(4, status=ModelStatus.rejected), "rejected"),
    ):
        with pytest.raises(DeploymentError, match=words):
            check_ensemble(v3, [member], [4])
