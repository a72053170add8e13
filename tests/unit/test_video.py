"""Phones record sideways and store a display rotation: probe reads it, and the frames stage turns
the pixels upright, as the phone showed them."""

import cv2
import numpy as np
import pytest

from core.video import probe as probe_video
from tests.helpers import make_video
from workers.pipeline.options import PipelineOptions
from workers.pipeline.stages import StageContext, StageInputs, frames, probe


def upright_image(h=96, w=64) -> np.ndarray:
    img = np.full((h, w, 3), 40, np.uint8)
    img[4:28, 4:24] = (230, 30, 30)  # a red block top left, as the person held the phone
    img[h - 20 : h - 4, w - 16 : w - 4] = (30, 30, 230)  # a blue one bottom right
    return img


def sideways_video(path, display_cw: int):
    """Pixels stored turned against the display rotation; the player turns them ``display_cw``
    degrees clockwise back to upright."""
    stored = np.ascontiguousarray(np.rot90(upright_image(), k=display_cw // 90))  # rot90 turns counter-clockwise
    return make_video(path, seconds=1.0, image=stored, display_ccw=-display_cw)


@pytest.mark.parametrize("display_cw", [0, 90, 180, 270])
def test_rotated_phone_video_frames_come_out_upright(tmp_path, display_cw):
    video = sideways_video(tmp_path / "phone.mp4", display_cw)
    assert probe_video(video).rotation == display_cw
    ctx = StageContext(tmp_path / "ws", StageInputs(video=video), PipelineOptions(frames_fps=10))
    ctx.workspace.mkdir()
    probe(ctx)
    frames(ctx)
    out = cv2.imread(str(ctx.path("frames", "full", "000000.jpg")))[..., ::-1]
    want = upright_image()
    assert out.shape == want.shape
    assert np.abs(out.astype(int) - want.astype(int)).mean() < 12  # JPEG and chroma subsampling
    assert out[10:20, 8:20, 0].mean() > 150 and out[80:88, 52:58, 2].mean() > 150
