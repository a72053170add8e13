"""Rotation and pose conventions (DESIGN.md), NumPy only, shared by every layer.

- Poses are camera-to-world ``T_wc = [R_wc | c]`` with the OpenCV camera frame (x right, y down,
  z forward).
- The motion from pose t to t+1 in camera frame t (the action, ``core.action``):
  ``dx_t = R_wc(t)^T (c_{t+1} - c_t)``, ``dR_t = R_wc(t)^T R_wc(t+1)``.
- Rotations as 6D are the first two columns of ``dR``, flattened ``[r11, r21, r31, r12, r22, r32]``.
- Quaternion order is named at every boundary: ``wxyz`` (COLMAP, MuJoCo) or ``xyzw`` (scipy, TUM).

Example::

    >>> import numpy as np
    >>> R = rot_z(0.1); c = np.array([1.0, 2.0, 3.0])
    >>> q = quat_xyzw_from_matrix(R)
    >>> bool(np.allclose(matrix_from_quat_xyzw(q), R))
    True
"""

from __future__ import annotations

import numpy as np

# --- rotations --------------------------------------------------------------------------------


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (radians) about ``axis``."""
    axis = np.asarray(axis, dtype=float)
    n = np.linalg.norm(axis)
    if n < 1e-12 or abs(angle) < 1e-15:
        return np.eye(3)
    k = axis / n
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def rotvec(R: np.ndarray) -> np.ndarray:
    """Axis times angle of a rotation matrix (the inverse of :func:`axis_angle`)."""
    cos = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-8:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    if np.pi - angle < 1e-6:
        # near 180°: axis from the symmetric part
        M = (R + np.eye(3)) / 2
        axis = M[np.argmax(np.diag(M))]
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w / (2 * np.sin(angle)) * angle


def rotation_angle(R: np.ndarray) -> float:
    """Angle (radians) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


# --- quaternions (order named) ----------------------------------------------------------------


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [3, 0, 1, 2]]


def quat_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    return wxyz_to_xyzw(quat_wxyz_from_matrix(R))


def matrix_from_quat_xyzw(q: np.ndarray) -> np.ndarray:
    return matrix_from_quat_wxyz(xyzw_to_wxyz(q))


# --- poses ------------------------------------------------------------------------------------


def pose_matrix(R: np.ndarray, c: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, c
    return T


def camera_to_world_from_colmap(qvec_wxyz: np.ndarray, tvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's ``cam_from_world`` (``R_cw``, ``t_cw``) to camera-to-world ``(R_wc, c)``.

    ``R_wc = R_cw^T`` and ``c = -R_cw^T t_cw`` (not ``tvec`` itself: that is not the centre).
    """
    R_cw = matrix_from_quat_wxyz(qvec_wxyz)
    return R_cw.T, -R_cw.T @ np.asarray(tvec, dtype=float)


def relative_motion(R_t: np.ndarray, c_t: np.ndarray, R_t1: np.ndarray, c_t1: np.ndarray):
    """Motion from pose t to t+1, in camera frame t: ``(dx, dR)``."""
    return R_t.T @ (c_t1 - c_t), R_t.T @ R_t1


def apply_motion(R_t: np.ndarray, c_t: np.ndarray, dx: np.ndarray, dR: np.ndarray):
    """The pose reached by applying motion ``(dx, dR)`` at pose t (inverse of :func:`relative_motion`)."""
    return R_t @ dR, c_t + R_t @ dx


# --- 6D rotations -----------------------------------------------------------------------------


def rot6d_from_matrix(R: np.ndarray) -> np.ndarray:
    """``[r11, r21, r31, r12, r22, r32]``: the first two columns (Zhou et al., CVPR 2019)."""
    R = np.asarray(R)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def matrix_from_rot6d(r6: np.ndarray) -> np.ndarray:
    """Gram–Schmidt on the two columns; works on a batch ``(..., 6)``."""
    r6 = np.asarray(r6, dtype=float)
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    a2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=-1, keepdims=True)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def scale_intrinsics(params, size: tuple[int, int], new_size: tuple[int, int]) -> list[float]:
    """PINHOLE ``fx fy cx cy`` measured at image ``size`` (w, h), for the same camera at ``new_size``
    (pixel centres at +0.5: a principal point at the centre stays at the centre).

    >>> scale_intrinsics([1000, 1000, 639.5, 479.5], (1280, 960), (640, 480))
    [500.0, 500.0, 319.5, 239.5]
    """
    fx, fy, cx, cy = (float(v) for v in params[:4])
    sx, sy = new_size[0] / size[0], new_size[1] / size[1]
    return [fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5]
