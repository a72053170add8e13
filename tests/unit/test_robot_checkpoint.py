"""A trained checkpoint (policy.runtime) runs through the controller; one of another task is refused."""

import pytest

from robot.controller import Controller, Refusal
from robot.drivers import make_robot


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
    robot = make_robot("sim", {"task": "push", "width": 64, "height": 48})
    ctl = Controller(robot, tmp_path / "episodes", tmp_path / "cache")
    ctl.open()
    try:
        ctl.arm("tester")
        with pytest.raises(Refusal) as refused:
            ctl.start_episode({"policy": {"kind": "checkpoint", "path": str(checkpoints / "stack")}, "seed": 3})
        assert refused.value.status == 422 and "stack" in refused.value.message
        view = ctl.start_episode(
            {"policy": {"kind": "checkpoint", "path": str(checkpoints / "push")}, "seed": 3, "max_steps": 4}
        )
        ctl.runs[view["id"]].thread.join(timeout=60)
        result = ctl.episode(view["id"])["result"]
        assert result["outcome"] == "max_steps" and result["steps"] == 4
        # a step of the data's median normalised length moves its median metric step: 0.006 / 0.5
        assert result["step_length_m"] == pytest.approx(0.012) and "median_step_norm" in result["step_length_source"]
        assert result["latency"]["inference_s"]["median_ms"] > 0
    finally:
        ctl.close()
