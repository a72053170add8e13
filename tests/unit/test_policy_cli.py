"""The ``policy`` click group: train then eval on a tiny snapshot; bad input refused with the reason."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from policy.cli import cli

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def snap_dir(synthetic_snapshot):
    return synthetic_snapshot(6, steps=5, splits=("train", "train", "test"))


def test_cli_trains_then_evaluates(snap_dir, tmp_path):
    runner = CliRunner()
    out = tmp_path / "ckpt"
    result = runner.invoke(
        cli,
        [
            "train",
            str(snap_dir),
            "--model",
            "paper",
            "--augment",
            "crop,flip",
            "--steps",
            "3",
            "--batch-size",
            "2",
            "--size",
            "72",
            "--crop",
            "64",
            "--history",
            "2",
            "--out",
            str(out),
            "--seed",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())
    assert config["augmentations"] == ["crop", "flip"] and config["preprocess"]["history"] == 2
    result = runner.invoke(
        cli,
        ["eval", str(out), str(snap_dir), "--split", "test", "--bootstrap", "50", "--json", str(tmp_path / "r.json")],
    )
    assert result.exit_code == 0, result.output
    assert "| bc_mse |" in result.output and "random / policy" in result.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["split"] == "test" and report["steps"] == 10


def test_cli_refuses_bad_input_with_the_reason(snap_dir, tmp_path):
    runner = CliRunner()
    result = runner.invoke(cli, ["train", str(snap_dir), "--augment", "crop,blur", "--out", str(tmp_path / "x")])
    assert result.exit_code != 0 and "unknown augmentation ['blur']" in result.output
    assert cli.name == "policy"
    result = runner.invoke(cli, ["train", str(snap_dir), "--history", "9", "--out", str(tmp_path / "y")])
    assert result.exit_code != 0 and "history 9 must be 1 (one frame) to 4 steps" in result.output
    assert not (tmp_path / "y" / "config.json").exists()
