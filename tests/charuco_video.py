"""Synthetic calibration videos: the printed ChArUco board seen through a camera of known
intrinsics and distortion from a path of poses, written as H.264 — ground truth for calibration.

Each output pixel is traced back exactly: undistorted (``cv2.undistortPoints``) to its ray, the ray
met with the board's plane, the board's texture sampled there. Rendering at twice the size and
shrinking with area averaging keeps the squares' edges anti-aliased like a real camera's.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from core.calibration_board import BOARD
from workers.devices.calibration import opencv_board

SUPERSAMPLE = 2


def rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def sweep_poses(n: int, distance_mm: float = 330.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board-to-camera poses (R, t in mm) of a hand-held sweep: tilted 20–35° in turn each way,
    the board sliding towards each edge and corner of the frame, nearer and further."""
    poses = []
    for k in range(n):
        s = 2 * np.pi * k / n
        R = rotation(32 * np.sin(s), 28 * np.sin(2 * s + 0.7), 12 * np.sin(3 * s))
        t = np.array([120 * np.sin(s + 0.4), 90 * np.sin(2 * s), distance_mm + 60 * np.sin(3 * s + 1.0)])
        poses.append((R, t))
    return poses


class BoardCamera:
    """Renders the board through ``K`` and ``dist`` (OpenCV's k1 k2 p1 p2 [k3]) at ``size``."""

    def __init__(self, K: np.ndarray, dist: np.ndarray, size: tuple[int, int], px_per_mm: float = 4.0):
        self.K, self.dist, self.size = np.asarray(K, float), np.asarray(dist, float), size
        self.px_per_mm = px_per_mm
        w, h = BOARD.board_mm
        self.texture = opencv_board().generateImage((round(w * px_per_mm), round(h * px_per_mm)), marginSize=0)
        # the ray of every (supersampled) output pixel, once: normalised, distortion removed
        W, H = size[0] * SUPERSAMPLE, size[1] * SUPERSAMPLE
        u, v = np.meshgrid((np.arange(W) + 0.5) / SUPERSAMPLE - 0.5, (np.arange(H) + 0.5) / SUPERSAMPLE - 0.5)
        pix = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        rays = cv2.undistortPoints(pix, self.K, self.dist).reshape(H, W, 2).astype(np.float32)
        self.x, self.y = rays[..., 0], rays[..., 1]
        self.grid = (H, W)

    def render(self, R: np.ndarray, t: np.ndarray, background: np.ndarray) -> np.ndarray:
        """A gray frame: the board at pose (R, t) — board millimetres to camera — over ``background``."""
        # board point (X, Y, 0) mm → camera R·X + t: on normalised rays that is the homography
        # [r1 r2 t]; its inverse takes each pixel's ray back to the board
        A = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])).astype(np.float32)
        w = A[2, 0] * self.x + A[2, 1] * self.y + A[2, 2]
        s = self.px_per_mm / w
        mx = (A[0, 0] * self.x + A[0, 1] * self.y + A[0, 2]) * s - 0.5
        my = (A[1, 0] * self.x + A[1, 1] * self.y + A[1, 2]) * s - 0.5
        mx[w <= 0] = -1e6  # behind the camera
        big = cv2.resize(background, (self.grid[1], self.grid[0]), interpolation=cv2.INTER_LINEAR)
        board = cv2.remap(self.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        inside = cv2.remap(
            np.full_like(self.texture, 255), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        a = inside.astype(np.float32) / 255
        out = a * board + (1 - a) * big
        return cv2.resize(out, self.size, interpolation=cv2.INTER_AREA).clip(0, 255).astype(np.uint8)


def write_video(path: Path, grays: list[np.ndarray], fps: int = 30) -> Path:
    h, w = grays[0].shape
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.time_base = Fraction(1, fps)
        s.options = {"crf": "18"}
        for i, g in enumerate(grays):
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(np.repeat(g[..., None], 3, axis=2)), format="rgb24")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def background(size: tuple[int, int], seed: int = 0) -> np.ndarray:
    """A desk-like blotchy gray, so frames without the board are not blank."""
    rng = np.random.default_rng(seed)
    small = rng.integers(60, 200, (size[1] // 16 + 1, size[0] // 16 + 1)).astype(np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, size, interpolation=cv2.INTER_CUBIC), (0, 0), 3)


def board_video(
    path: Path,
    K: np.ndarray,
    dist: np.ndarray,
    size: tuple[int, int] = (640, 480),
    frames: int = 90,
    board_frames: set[int] | None = None,
    seed: int = 0,
) -> Path:
    """``frames`` frames of the sweep; the board appears only in ``board_frames`` when given."""
    cam = BoardCamera(K, dist, size)
    bg = background(size, seed).astype(np.float32)
    rng = np.random.default_rng(seed)
    grays = []
    for k, (R, t) in enumerate(sweep_poses(frames)):
        if board_frames is not None and k not in board_frames:
            img = bg.copy()
        else:
            img = cam.render(R, t, bg).astype(np.float32)
        grays.append((img + rng.normal(0, 2.0, img.shape)).clip(0, 255).astype(np.uint8))
    return write_video(path, grays)
