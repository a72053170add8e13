"""A trained checkpoint (policy.runtime) runs through the controller; one of another task is refused."""

import pytest

from robot.controller import Refusal
from tests.helpers import armed_sim_controller, run_to_end


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    from policy.checkpoint import save_checkpoint
    from policy.models import build_model

    root = tmp_path_factory.mktemp("ckpt")
    for task in ("push", "stack"):
        cfg = {
            "model": "paper",
            "model_params": {"input_size": 64},
            "task": task,
            "preprocess": {"size": 72, "crop": 64},
        }
        save_checkpoint(
            root / task,
            build_model("paper", {"input_size": 64}),
            cfg,
            {"median_step_norm": 0.5, "median_metric_step_m": 0.006},
        )
    return root


def test_a_checkpoint_runs_and_a_wrong_task_is_refused(checkpoints, tmp_path):
    with armed_sim_controller(tmp_path) as ctl:
        with pytest.raises(Refusal) as refused:
            ctl.start_episode({"policy": {"kind": "checkpoint", "path": str(checkpoints / "stack")}, "seed": 3})
        assert refused.value.status == 422 and "stack" in refused.value.message
        request = {"policy": {"kind": "checkpoint", "path": str(checkpoints / "push")}, "seed": 3, "max_steps": 4}
        result = run_to_end(ctl, request)["result"]
        assert result["outcome"] == "max_steps" and result["steps"] == 4
        # a step of the data's median normalised length moves its median metric step: 0.006 / 0.5
        assert result["step_length_m"] == pytest.approx(0.012) and "median_step_norm" in result["step_length_source"]
        assert result["latency"]["inference_s"]["median_ms"] > 0
