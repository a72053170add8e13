"""Device calibration on synthetic ChArUco videos: the board rendered through a camera of known
intrinsics and distortion (tests/charuco_video.py), encoded as H.264, calibrated for real."""

import cv2
import numpy as np
import pytest

from core.geometry import scale_intrinsics
from tests.charuco_video import BoardCamera, background, board_video, write_video
from workers.devices.calibration import CalibrationRefused, calibrate_video, opencv_board
from workers.pipeline.stages import camera_model

K_TRUE = np.array([[520.0, 0, 322.0], [0, 515.0, 245.0], [0, 0, 1]])
DIST_TRUE = np.array([-0.25, 0.08, 0.001, -0.0015, 0.0])  # a phone-like barrel distortion


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    return board_video(tmp_path_factory.mktemp("cal") / "board.mp4", K_TRUE, DIST_TRUE)


def test_a_sweep_of_the_board_recovers_the_intrinsics_and_distortion(sweep):
    cal = calibrate_video(sweep)
    fx, fy, cx, cy, k1, k2, p1, p2 = cal.params
    # stated tolerance: focal lengths within 1 %, principal point within 3 px, k1/k2 within 0.03
    assert abs(fx / K_TRUE[0, 0] - 1) < 0.01 and abs(fy / K_TRUE[1, 1] - 1) < 0.01, cal.params
    assert abs(cx - K_TRUE[0, 2]) < 3 and abs(cy - K_TRUE[1, 2]) < 3, cal.params
    assert abs(k1 - DIST_TRUE[0]) < 0.03 and abs(k2 - DIST_TRUE[1]) < 0.03, cal.params
    assert (cal.width, cal.height) == (640, 480)
    assert cal.rms_px < 0.5 and cal.coverage >= 0.5 and cal.frames_used >= 12
    assert cal.frames_with_board <= cal.frames_examined == 90


def test_the_board_png_the_api_serves_is_the_board_the_detector_expects():
    from server.api.routes.devices import calibration_board

    png = calibration_board(None).body
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    _corners, ids, _m, _mi = cv2.aruco.CharucoDetector(opencv_board()).detectBoard(img)
    assert ids is not None and len(ids) == 24  # every inner corner of the 7×5 board


def test_a_video_without_the_board_is_refused(tmp_path):
    bg = background((640, 480))
    video = write_video(tmp_path / "desk.mp4", [bg] * 45)
    with pytest.raises(CalibrationRefused, match=r"the board was found in 0 of 45 frames"):
        calibrate_video(video)


def test_too_few_frames_with_the_board_are_refused(tmp_path):
    video = board_video(tmp_path / "brief.mp4", K_TRUE, DIST_TRUE, frames=60, board_frames={5, 15, 25, 35, 45})
    with pytest.raises(CalibrationRefused, match=r"found in [1-5] of 60 frames examined; at least 12"):
        calibrate_video(video)


def test_square_on_views_are_refused_rather_than_fitted(tmp_path):
    """Fronto-parallel views fit exactly with a focal length 15× too long: refused for want of tilt."""
    cam = BoardCamera(K_TRUE, np.zeros(5), (640, 480))
    bg = background((640, 480)).astype(np.float32)
    poses = [(np.eye(3), np.array([110 * np.sin(s), 80 * np.sin(2 * s), 330 + 40 * np.sin(3 * s)])) for s in
             np.linspace(0, 2 * np.pi, 40, endpoint=False)]  # fmt: skip
    video = write_video(tmp_path / "flat.mp4", [cam.render(R, t, bg) for R, t in poses])
    with pytest.raises(CalibrationRefused, match="tilted"):
        calibrate_video(video)


def test_a_calibration_becomes_colmaps_camera_and_scales_to_the_device():
    assert camera_model([500, 500, 320, 240], None) == ("PINHOLE", [500, 500, 320, 240])
    assert camera_model([500, 500, 320, 240], [0, 0, 0, 0]) == ("PINHOLE", [500, 500, 320, 240])
    assert camera_model([500, 500, 320, 240], [-0.2, 0.1, 0, 0])[0] == "OPENCV"
    model, params = camera_model([500, 500, 320, 240], [-0.2, 0.1, 0, 0, 0.3])
    assert model == "FULL_OPENCV" and params[8:] == [0.3, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="k1 k2 p1 p2"):
        camera_model([500, 500, 320, 240], [0.1, 0.2])
    # measured at 1280×960, used at 640×480: focal halves, the principal point keeps its pixel centre
    assert scale_intrinsics([1000, 1000, 639.5, 479.5], (1280, 960), (640, 480)) == [500, 500, 319.5, 239.5]


@pytest.mark.slow
def test_a_known_lens_with_a_large_coefficient_is_trusted_not_refused(sim_videos, tmp_path):
    """COLMAP's bogus-camera check refuses a distortion coefficient over 1 (the TUM Kinect's k3 is
    1.16): with known intrinsics held fixed, every frame must still register, with those parameters."""
    from sim.tool import Intrinsics
    from workers.pipeline.offline import run_offline

    K = Intrinsics.for_size(320, 240)
    dist = [0.0, 0.0, 0.0, 0.0, 1.2]
    report = run_offline(
        sim_videos["push"] / "video.mp4",
        tmp_path / "ws",
        mask=sim_videos["push"] / "tool_mask.png",
        intrinsics=[K.fx, K.fy, K.cx, K.cy],
        distortion=dist,
    )
    assert report["camera"]["model"] == "FULL_OPENCV"
    assert report["camera"]["params"] == pytest.approx([K.fx, K.fy, K.cx, K.cy, *dist, 0, 0, 0], abs=1e-5)
    assert report["registered"] == report["frames"], report
