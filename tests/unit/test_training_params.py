"""The training job's parameters as the API checks them (core.training, no torch): the input size, the average."""

from __future__ import annotations

import pytest

from core.training import TrainingParamsError, check_train_params


def test_a_training_job_may_choose_its_input_size_within_the_frame():
    params = check_train_params({"dataset_id": 1, "model": "spatial", "preprocess": {"size": 72, "crop": 64}})
    assert params["preprocess"] == {"size": 72, "crop": 64}
    assert check_train_params({"dataset_id": 1, "preprocess": {}})["preprocess"] == {"size": 240, "crop": 224}
    two = check_train_params({"dataset_id": 1, "preprocess": {"size": 72, "crop": 64, "history": 2}})
    assert two["preprocess"] == {"size": 72, "crop": 64, "history": 2}
    for bad, words in [
        ({"size": 72, "crop": 80}, "32 ≤ crop ≤ size ≤ 240"),
        ({"size": 300, "crop": 224}, "32 ≤ crop ≤ size ≤ 240"),
        ({"size": 72.5, "crop": 64}, "whole numbers"),
        ({"size": 72, "crop": 64, "mean": [0, 0, 0]}, "size, crop and history only"),
        ("72x64", "size, crop and history only"),
        ({"size": 72, "crop": 64, "history": 0}, "history must be a whole number of steps from 1 to 4"),
        ({"size": 72, "crop": 64, "history": 5}, "history must be a whole number of steps from 1 to 4"),
        ({"size": 72, "crop": 64, "history": True}, "history must be a whole number"),
    ]:
        with pytest.raises(TrainingParamsError, match=words):
            check_train_params({"dataset_id": 1, "preprocess": bad})


def test_the_checked_input_size_trains_a_model_of_that_size(tmp_path):
    """What the API lets through, the trainer takes: the config carries it to the checkpoint."""
    from policy.train import TrainConfig

    params = check_train_params({"dataset_id": 1, "model": "spatial", "preprocess": {"size": 72, "crop": 64}})
    cfg = TrainConfig(model=params["model"], preprocess=params["preprocess"]).checked()
    assert cfg.preprocess["size"] == 72 and cfg.model_params["input_size"] == 64


def test_a_training_job_may_keep_a_moving_average_of_its_weights():
    from policy.train import TrainConfig

    assert check_train_params({"dataset_id": 1, "ema": 0.999})["ema"] == 0.999
    assert TrainConfig(ema=check_train_params({"dataset_id": 1, "ema": 0})["ema"]).checked().ema == 0
    for bad in (1, 1.0, -0.1, True, "0.9"):
        with pytest.raises(TrainingParamsError, match="ema must be 0 .off. or a decay per step"):
            check_train_params({"dataset_id": 1, "ema": bad})
