"""Real hand-held video (../shared/data/video): the rotation-dominant TUM fr1/rpy clip — the camera
mostly turns on the spot, so structure from motion has little parallax — must either come out
right (orientations within a few degrees of the motion capture) or be flagged; never pass as good."""

import json

import numpy as np
import pytest

from core.geometry import rotation_angle
from core.trajectory import ate_rmse, read_tum
from tests.helpers import ROOT
from workers.pipeline.offline import run_offline

RPY = ROOT.parent / "shared" / "data" / "video" / "tum-fr1-rpy"


@pytest.mark.slow
@pytest.mark.skipif(not (RPY / "video.mp4").exists(), reason=f"no real video at {RPY} (the team's shared data)")
def test_rotation_dominant_footage_is_never_passed_as_good(tmp_path):
    report = run_offline(RPY / "video.mp4", tmp_path / "ws")
    flags = {f["flag"] for f in report["flags"]}
    est, gt = read_tum(tmp_path / "ws" / "trajectory.txt"), read_tum(RPY / "groundtruth.txt")
    idx = [int(np.argmin(np.abs(gt.stamps - s))) for s in est.stamps]
    _ate, (_s, R_align, _t) = ate_rmse(est.c, gt.c[idx])
    err = np.median(
        [np.degrees(rotation_angle((R_align @ Re).T @ Rg)) for Re, Rg in zip(est.R, gt.R[idx], strict=True)]
    )
    assert flags or err < 5.0, f"passed as good with a median orientation error of {err:.1f}°"
    # and the page can say why: every raised flag is in the registry with its reason
    quality = json.loads((tmp_path / "ws" / "quality.json").read_text())
    assert all(f["reason"] for f in quality["flags"])
