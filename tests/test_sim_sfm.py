"""pycolmap recovers the camera trajectory of a simulated demonstration video."""

import json

import numpy as np
import pytest

from sim.record import EpisodeConfig, record_episode
from workers.geometry import ate_rmse, path_length, read_tum
from workers.sfm import SfmOptions, reconstruct
from workers.video import write_frames


@pytest.mark.slow
def test_sfm_registers_and_tracks_a_simulated_episode(tmp_path):
    ep = tmp_path / "ep"
    record_episode(EpisodeConfig(task="stack", seed=21), ep)
    meta = json.loads((ep / "meta.json").read_text())
    assert meta["aberrant"] is None
    gt = read_tum(ep / "groundtruth.txt")
    sampled = write_frames(ep / "video.mp4", tmp_path / "frames", every=3)
    result = reconstruct(tmp_path / "frames", [f.name for f in sampled], tmp_path / "sfm",
                         SfmOptions(mask_path=ep / "tool_mask.png", max_num_features=2048))
    assert result.registered_ratio >= 0.95, f"{len(result.poses)}/{len(sampled)} registered"
    names = [f.name for f in sampled if f.name in result.poses]
    est = np.array([result.poses[n][1] for n in names])
    true = np.array([gt.c[int(n[:6])] for n in names])
    ate, _ = ate_rmse(est, true)
    length = path_length(np.array([gt.c[f.index] for f in sampled]))
    assert ate < 0.01 * length, f"ATE {ate:.4f} m on a {length:.2f} m path"
    # self-calibration finds the simulated camera's focal length
    assert result.camera["params"][0] == pytest.approx(meta["intrinsics"]["fx"], rel=0.03)
