"""Device calibration from a short video of the printed ChArUco board (core.calibration_board).

Frames are sampled across the video, the board's corners found in each (OpenCV's CharucoDetector),
and the views that show enough of it go to ``cv2.calibrateCameraExtended`` with the pinhole model
and the distortion ``k1 k2 p1 p2`` — COLMAP's OPENCV camera, which reconstruction then uses as is.
``k3`` is held at zero: a hand-held clip of one board rarely constrains the sixth-order term, and
left free it trades off against ``k1, k2`` and bends the edges of the image where the board never
was. A calibration is refused, with a reason a person can act on, when too few frames show the
board, when the model does not fit the corners (RMS reprojection error), when the corners cover too
little of the image, or when the focal length is poorly determined (views too alike, e.g. all
square-on). :class:`CalibrationLimits` holds the thresholds and docs/pipeline.md justifies them.

Example::

    cal = calibrate_video(Path("board.mp4"))
    cal.params        # [fx, fy, cx, cy, k1, k2, p1, p2] at cal.width × cal.height
    cal.rms_px        # e.g. 0.31
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from core.calibration_board import BOARD, CharucoBoardSpec
from core.video import VideoError, frames, probe

CAMERA_MODEL = "OPENCV"  # fx fy cx cy k1 k2 p1 p2, as COLMAP names it
COVERAGE_GRID = (8, 6)  # cells across × down of the image that the corners should reach


class CalibrationRefused(ValueError):
    """The video cannot give a calibration worth keeping; the message says what to change."""


@dataclass(frozen=True)
class CalibrationLimits:
    min_views: int = 12  # frames that show the board well enough
    min_corners: int = 8  # corners in one frame for it to count (of the board's 24)
    max_rms_px: float = 1.0  # RMS reprojection error over every corner used
    min_coverage: float = 0.5  # share of the image's COVERAGE_GRID cells that hold a corner
    max_focal_std: float = 0.01  # the focal length's standard deviation, relative to it
    # Square-on views cannot separate the focal length from the distance (a fit to them alone is
    # exact and wrong, and its standard deviation says nothing): some views must be tilted.
    min_tilt_deg: float = 15.0
    min_tilted_views: int = 4
    max_views: int = 40  # views used; more cost time and add nothing
    max_examined: int = 240  # frames looked at, spread over the whole video


@dataclass
class Calibration:
    width: int
    height: int
    params: list[float]  # CAMERA_MODEL's: fx fy cx cy k1 k2 p1 p2
    rms_px: float
    frames_examined: int
    frames_with_board: int
    frames_used: int
    coverage: float
    focal_std: float  # relative standard deviation of fx

    @property
    def intrinsics(self) -> list[float]:
        return self.params[:4]

    @property
    def distortion(self) -> list[float]:
        return self.params[4:]

    def to_json(self) -> dict:
        return {"camera_model": CAMERA_MODEL, **asdict(self)}


def opencv_board(spec: CharucoBoardSpec = BOARD):
    """OpenCV's board for ``spec`` (the API renders the printable PNG from the same numbers; a test
    checks that this detector finds every corner of that PNG)."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_mm, spec.marker_mm, dictionary)


@dataclass
class View:
    frame: int
    object_points: np.ndarray  # (N, 1, 3) float32, board millimetres
    image_points: np.ndarray  # (N, 1, 2) float32, pixels


def detect_views(
    video: Path,
    spec: CharucoBoardSpec = BOARD,
    limits: CalibrationLimits = CalibrationLimits(),
    progress: Callable[[float, str], None] | None = None,
) -> tuple[list[View], tuple[int, int], int]:
    """The frames that show at least ``limits.min_corners`` of the board's corners; the (upright)
    frame size; the number of frames examined."""
    report = progress or (lambda _f, _m: None)
    try:
        info = probe(video, decode_one=True)
    except VideoError as e:
        raise CalibrationRefused(f"the calibration video cannot be read: {e}") from e
    total = info.frames or int(round(info.fps * info.duration_s)) or limits.max_examined
    every = max(1, -(-total // limits.max_examined))  # ceil: at most max_examined frames
    rot = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}.get(info.rotation)
    board = opencv_board(spec)
    detector = cv2.aruco.CharucoDetector(board)
    views, examined, size = [], 0, None
    for i, _stamp, rgb in frames(video, every):
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if rot is not None:
            gray = cv2.rotate(gray, rot)  # upright, as the pipeline's frames are
        size = (gray.shape[1], gray.shape[0])
        examined += 1
        corners, ids, _marker_corners, _marker_ids = detector.detectBoard(gray)
        if ids is not None and len(ids) >= limits.min_corners:
            obj, img = board.matchImagePoints(corners, ids)
            views.append(View(i, obj.astype(np.float32), img.astype(np.float32)))
        if examined % 10 == 0:
            report(min(0.8, 0.8 * i / max(1, total)), f"frame {i}/{total}: the board in {len(views)}")
    if size is None:
        raise CalibrationRefused("the calibration video has no frames that can be decoded")
    return views, size, examined


def coverage(views: list[View], size: tuple[int, int]) -> float:
    """Share of the image's COVERAGE_GRID cells that hold at least one detected corner."""
    gx, gy = COVERAGE_GRID
    pts = np.concatenate([v.image_points.reshape(-1, 2) for v in views]) if views else np.zeros((0, 2))
    cells = {(int(u * gx / size[0]), int(v * gy / size[1])) for u, v in pts if 0 <= u < size[0] and 0 <= v < size[1]}
    return len(cells) / (gx * gy)


def spread(views: list[View], n: int) -> list[View]:
    """``n`` views evenly spread over the video (consecutive frames are nearly the same view)."""
    if len(views) <= n:
        return views
    return [views[int(k)] for k in np.linspace(0, len(views) - 1, n).round()]


def _solve(views: list[View], size: tuple[int, int]):
    flags = cv2.CALIB_FIX_K3
    rms, K, dist, rvecs, _t, std_intrinsics, _std_extrinsics, per_view = cv2.calibrateCameraExtended(
        [v.object_points for v in views], [v.image_points for v in views], size, None, None, flags=flags
    )
    # the angle between the board's normal and the optical axis, per view
    tilts = np.degrees([np.arccos(min(1.0, abs(cv2.Rodrigues(r)[0][2, 2]))) for r in rvecs])
    return float(rms), K, dist.ravel(), std_intrinsics.ravel(), per_view.ravel(), tilts


def calibrate_views(
    views: list[View], size: tuple[int, int], examined: int, limits: CalibrationLimits = CalibrationLimits()
) -> Calibration:
    """Intrinsics and distortion from the detected views, or CalibrationRefused with the reason."""
    if len(views) < limits.min_views:
        raise CalibrationRefused(
            f"the board was found in {len(views)} of {examined} frames examined; at least {limits.min_views} are "
            f"needed (each with {limits.min_corners} or more of its {BOARD.corners} corners): film the whole board, "
            "flat and well lit, for 10–20 seconds from several angles"
        )
    used = spread(views, limits.max_views)
    rms, K, dist, std, per_view, tilts = _solve(used, size)
    # A few blurred frames (fast motion, rolling shutter) can dominate the error: drop the views
    # far worse than the rest once, if enough remain, and solve again.
    keep = [v for v, e in zip(used, per_view, strict=True) if e <= max(3 * np.median(per_view), 0.5)]
    if len(keep) < len(used) and len(keep) >= limits.min_views:
        used = keep
        rms, K, dist, std, per_view, tilts = _solve(used, size)
    cover = coverage(used, size)
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    focal_std = float(std[0] / fx)
    if rms > limits.max_rms_px:
        raise CalibrationRefused(
            f"the corners are reprojected with an RMS error of {rms:.2f} px (at most {limits.max_rms_px:.1f} px): "
            "the board may not be flat, or the frames are blurred — move more slowly, in better light"
        )
    if cover < limits.min_coverage:
        raise CalibrationRefused(
            f"the board's corners reach {100 * cover:.0f} % of the image (at least {100 * limits.min_coverage:.0f} % "
            "is needed to measure the lens's distortion): bring the board into the corners and edges of the frame"
        )
    tilted = int(np.sum(tilts >= limits.min_tilt_deg))
    if tilted < limits.min_tilted_views:
        raise CalibrationRefused(
            f"the board is tilted by {limits.min_tilt_deg:.0f}° or more in {tilted} of {len(used)} views (at least "
            f"{limits.min_tilted_views} are needed to measure the focal length): tilt the board (or the camera) by "
            "20–45° in several directions rather than filming it square-on"
        )
    if not focal_std <= limits.max_focal_std:
        raise CalibrationRefused(
            f"the focal length is uncertain by {100 * focal_std:.1f} % (at most {100 * limits.max_focal_std:.0f} %): "
            "tilt the board (or the camera) by 20–45° in several directions rather than filming it square-on"
        )
    return Calibration(
        width=size[0],
        height=size[1],
        params=[fx, fy, cx, cy, *map(float, dist[:4])],
        rms_px=rms,
        frames_examined=examined,
        frames_with_board=len(views),
        frames_used=len(used),
        coverage=cover,
        focal_std=focal_std,
    )


def calibrate_video(
    video: Path,
    spec: CharucoBoardSpec = BOARD,
    limits: CalibrationLimits = CalibrationLimits(),
    progress: Callable[[float, str], None] | None = None,
) -> Calibration:
    """Detect the board through ``video`` and calibrate from the frames that show it."""
    views, size, examined = detect_views(video, spec, limits, progress)
    if progress is not None:
        progress(0.85, f"calibrating from {min(len(views), limits.max_views)} views")
    return calibrate_views(views, size, examined, limits)
