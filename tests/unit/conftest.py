"""Fixtures shared by the unit tests (no services; tests/helpers.py has the plain helpers)."""

from __future__ import annotations

import pytest


@pytest.fixture
def torch_one_thread():
    """torch on one thread while a test runs: two OpenMP threads on two shared cores stall each other
    when other tests run beside these, and one thread gives the same kernels, so the same numbers,
    as a child process that sets it (tests/unit/test_policy_train.py). Use it with
    ``pytestmark = pytest.mark.usefixtures("torch_one_thread")``."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def synthetic_snapshot(tmp_path_factory):
    """``make(episodes, steps, splits, task="push")`` → the folder of a snapshot of
    ``policy.synthetic`` episodes, written once per distinct call in the session (read only)."""
    from policy.snapshot import write_snapshot
    from policy.synthetic import synthetic_episodes

    made = {}

    def make(episodes: int, steps: int, splits: tuple[str, ...], task: str = "push"):
        key = (episodes, steps, tuple(splits), task)
        if key not in made:
            folder = tmp_path_factory.mktemp("snapshot") / "snap"
            write_snapshot(folder, synthetic_episodes(episodes, steps=steps, splits=splits), {"task": task})
            made[key] = folder
        return made[key]

    return make
