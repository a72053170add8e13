"""bench/study.py's command line refuses what it cannot run, before any work starts."""

import subprocess
import sys
from pathlib import Path

import pytest

STUDY = Path(__file__).resolve().parents[2] / "bench" / "study.py"


@pytest.mark.parametrize("shard", ["2/2", "1/1", "-1/2", "a/2", "1"])
def test_a_shard_outside_its_processes_is_refused(shard, tmp_path):
    # shards count from 0: "2/2" would match no demo and record nothing, silently, as 1/2 and 2/2 once did
    run = subprocess.run(
        [sys.executable, str(STUDY), "--record-only", "--shard", shard, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    assert "--shard" in run.stderr
    assert not any(tmp_path.iterdir())


def test_the_shards_of_n_processes_are_0_to_n_minus_1():
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import shard_arg

    assert [shard_arg(f"{i}/3") for i in range(3)] == [(0, 3), (1, 3), (2, 3)]
