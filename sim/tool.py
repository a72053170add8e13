"""The reacher-grabber: a stick with two fingers at its end and a camera on the stick.

Everything here is in the camera frame (OpenCV: x right, y down, z forward), which is also the
tool body's frame, so the tool's pose *is* the camera-to-world pose ``T_wc``. The stick runs
forward just below the lens and the fingers sit at its end, so both fingertips show in the lower
part of the image, as in the paper's figures. The same tool is the demonstrator's device and the
robot's end-effector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FOVY_DEG = 50.0  # vertical field of view: a phone's main camera in landscape (~64° horizontal)

STICK_Y = 0.056  # the stick runs below the optical axis, under the line of sight to the fingertips
STICK_FROM_Z, STICK_TO_Z = -0.20, 0.30
STICK_RADIUS = 0.007
FINGER_Y = 0.055
FINGER_CENTRE_Z = 0.34
FINGER_HALF = (0.005, 0.011, 0.045)  # half-extents of a finger (x, y, z)
FINGER_GAP0 = 0.006  # a finger's centre |x| when fully closed (faces meet at x = 0 ± 1 mm)
FINGER_TRAVEL = 0.045  # each finger slides this far out when open: a 9 cm opening
TIP_Z = FINGER_CENTRE_Z + 0.04  # fingertip keypoint, near the finger's far end
TCP = np.array([0.0, FINGER_Y, 0.36])  # tool centre point: between the finger pads


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def for_size(cls, width: int, height: int, fovy_deg: float = FOVY_DEG) -> Intrinsics:
        f = (height / 2) / np.tan(np.radians(fovy_deg) / 2)
        # OpenCV puts pixel centres at integers; OpenGL's image spans [0, W] with centres at +0.5.
        return cls(fx=float(f), fy=float(f), cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def project(self, X_cam: np.ndarray) -> np.ndarray:
        """Pixel ``(u, v)`` of camera-frame points ``(N, 3)``; NaN behind the camera."""
        X = np.atleast_2d(X_cam)
        z = np.where(X[:, 2] > 1e-9, X[:, 2], np.nan)
        return np.stack([self.fx * X[:, 0] / z + self.cx, self.fy * X[:, 1] / z + self.cy], axis=1)

    def to_json(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


def tool_orientation(yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """``R_wc`` of a camera heading ``yaw`` (about world z, from +x), tilted down by ``pitch``.

    World z is up. Roll turns about the optical axis.
    """
    f = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(f, up)  # right
    z = np.cos(pitch) * f - np.sin(pitch) * up
    y = np.cross(z, x)  # down
    R = np.stack([x, y, z], axis=1)
    if roll:
        c, s = np.cos(roll), np.sin(roll)
        R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return R


def camera_centre_for_tcp(R_wc: np.ndarray, tcp_world: np.ndarray) -> np.ndarray:
    return np.asarray(tcp_world) - R_wc @ TCP
