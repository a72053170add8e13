"""Snapshot episodes from the pipeline's outputs and from simulated recordings, and the
``demoat dataset`` commands: the pipeline's actions agree with the simulator's ground truth, a
demo without gripper labels is refused unless told what to assume, snapshots round-trip."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from policy.snapshot import load_snapshot
from tests.helpers import ROOT
from workers.datasets.episodes import EpisodeError, from_sim_episode, from_workspace


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "server.cli", "dataset", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_workspace_becomes_an_episode_whose_actions_are_the_pipelines(processed_episode):
    with pytest.raises(EpisodeError, match="no gripper labels"):
        from_workspace(processed_episode, episode_id="d1")  # no finger detector ran
    (ep,) = from_workspace(processed_episode, episode_id="d1", scene="kitchen", missing_gripper="closed")
    rows = (processed_episode / "actions.csv").read_text().strip().splitlines()[1:]
    assert ep.actions.shape == (len(rows), 10) and len(ep.frames) == len(rows)
    first = rows[0].split(",")
    assert np.allclose(ep.actions[0, :9], [float(v) for v in first[3:12]], atol=1e-6)
    assert (ep.actions[:, 9] == 1).all() and ep.labels["gripper"] == "assumed closed"
    assert all(p.exists() and p.parent.name == "small" for p in ep.frames)


def test_the_pipelines_labels_agree_with_the_simulators(sim_videos, processed_episode):
    truth = from_sim_episode(sim_videos["push"])
    assert truth.frames.shape[1:] == (240, 240, 3)
    # the simulator works in metres: a normalised step times metric_scale_m is the true step in metres
    from core.trajectory import read_tum

    gt = read_tum(sim_videos["push"] / "groundtruth.txt")
    every = 3  # 30 fps sampled at 10
    true_steps = np.linalg.norm(np.diff(gt.c[::every][: len(truth.actions) + 1], axis=0), axis=1)
    metric = np.linalg.norm(truth.actions[:, :3], axis=1) * truth.metric_scale_m
    assert np.allclose(metric, true_steps, atol=1e-6)
    both = from_sim_episode(sim_videos["push"], workspace=processed_episode)
    assert both.actions.shape == both.actions_gt.shape
    d, g = both.actions[:, :3], both.actions_gt[:, :3]
    moving = np.linalg.norm(g, axis=1) > 0.05  # steps of at least 5 % of the largest
    cos = (d[moving] * g[moving]).sum(1) / np.linalg.norm(d[moving], axis=1) / np.linalg.norm(g[moving], axis=1)
    assert np.degrees(np.arccos(np.clip(np.median(cos), -1, 1))) < 5.0
    assert np.array_equal(both.actions[:, 9], both.actions_gt[:, 9])  # no detector: the simulator's gripper


def test_the_dataset_commands_build_describe_and_export(sim_videos, processed_episode, tmp_path):
    bad = run_cli("from-sim", sim_videos["push"], sim_videos["stack"], "--out", tmp_path / "mixed")
    assert bad.returncode != 0 and "mix tasks" in bad.stderr
    ws = tmp_path / "workspaces"
    shutil.copytree(processed_episode, ws / sim_videos["push"].name)
    r = run_cli("from-sim", sim_videos["push"], "--out", tmp_path / "snap", "--pipeline", ws, "--val-fraction", "0")
    assert r.returncode == 0, r.stderr
    snap = load_snapshot(tmp_path / "snap", verify=True)
    assert snap.manifest["label_source"] == "pipeline" and snap.select("train")[0].actions(ground_truth=True).any()
    info = run_cli("info", tmp_path / "snap")
    assert info.returncode == 0 and "(verified)" in info.stdout and "room" in info.stdout
    out = run_cli("export-lerobot", tmp_path / "snap", "--out", tmp_path / "lerobot")
    assert out.returncode == 0, out.stderr
    meta = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert meta["codebase_version"] == "v3.0" and meta["total_frames"] == snap.select("train")[0].steps
    again = run_cli("export-lerobot", tmp_path / "snap", "--out", tmp_path / "lerobot")
    assert again.returncode != 0  # an export never overwrites
