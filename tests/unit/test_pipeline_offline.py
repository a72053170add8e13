"""The whole pipeline (every stage, offline) on simulated episodes: a clean one comes out with an
accurate trajectory — camera centres and orientations — and no flag; an aberrant one comes out
flagged for what went wrong."""

import json

import numpy as np
import pytest

from core.geometry import rotation_angle
from core.trajectory import ate_rmse, path_length, read_tum
from sim.record import EpisodeConfig, record_episode
from workers.pipeline.offline import run_offline


def aligned_errors(ws, episode):
    """ATE as a share of the path, and the median orientation error (degrees) after the Sim(3)
    alignment of the estimate onto the ground truth."""
    est, gt = read_tum(ws / "trajectory.txt"), read_tum(episode / "groundtruth.txt")
    fps = json.loads((episode / "meta.json").read_text())["fps"]
    idx = [int(round(s * fps)) for s in est.stamps]
    ate, (_s, R_align, _t) = ate_rmse(est.c, gt.c[idx])
    angles = [np.degrees(rotation_angle((R_align @ R_e).T @ R_g)) for R_e, R_g in zip(est.R, gt.R[idx], strict=True)]
    return ate / path_length(gt.c[idx]), float(np.median(angles))


@pytest.mark.slow
def test_a_clean_episode_gives_an_accurate_trajectory_and_no_flag(processed_episode, sim_videos):
    report = json.loads((processed_episode / "report.json").read_text())
    assert report["flags"] == []
    assert report["registered"] >= 0.98 * report["frames"]
    ate_share, rot_deg = aligned_errors(processed_episode, sim_videos["push"])
    assert ate_share < 0.01 and rot_deg < 1.0, (ate_share, rot_deg)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("aberration", "flag"), [("lens_covered", "dark_frames"), ("dropped_frames", "dropped_frames")]
)
def test_an_aberrant_episode_is_flagged_for_what_went_wrong(tmp_path, aberration, flag):
    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="push", seed=34, width=320, height=240, aberrant=aberration), ep)
    report = run_offline(ep / "video.mp4", tmp_path / "ws", mask=ep / "tool_mask.png")
    assert flag in {f["flag"] for f in report["flags"]}, report["flags"]
