"""Camera trajectories: TUM files (``stamp tx ty tz qx qy qz qw``, camera-to-world, quaternion
``xyzw`` as TUM and evo expect) and their comparison with ground truth (Sim(3) alignment, ATE).

Example::

    traj = read_tum("trajectory.txt")
    rmse, _ = ate_rmse(traj.c, ground_truth.c)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.geometry import matrix_from_quat_xyzw, quat_xyzw_from_matrix


@dataclass
class Trajectory:
    """Camera-to-world poses with time stamps."""

    stamps: np.ndarray  # (N,)
    R: np.ndarray  # (N, 3, 3)
    c: np.ndarray  # (N, 3)

    def __len__(self) -> int:
        return len(self.stamps)


def tum_lines(traj: Trajectory) -> list[str]:
    """``stamp tx ty tz qx qy qz qw`` lines (quaternion xyzw, as TUM and evo expect)."""
    out = []
    for s, R, c in zip(traj.stamps, traj.R, traj.c, strict=True):
        q = quat_xyzw_from_matrix(R)
        out.append(f"{s:.6f} {c[0]:.9f} {c[1]:.9f} {c[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    return out


def write_tum(path: Path | str, traj: Trajectory) -> None:
    Path(path).write_text("\n".join(tum_lines(traj)) + "\n")


def read_tum(path: Path | str) -> Trajectory:
    rows = []
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rows.append([float(v) for v in line.split()])
    a = np.array(rows, dtype=float).reshape(-1, 8)
    R = np.array([matrix_from_quat_xyzw(q) for q in a[:, 4:8]]).reshape(-1, 3, 3)
    return Trajectory(stamps=a[:, 0], R=R, c=a[:, 1:4])


# --- evaluation -------------------------------------------------------------------------------


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True):
    """Similarity ``(s, R, t)`` minimising ``||dst - (s R src + t)||`` (Umeyama 1991)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    var_s = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def path_length(c: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()) if len(c) > 1 else 0.0


def ate_rmse(est_c: np.ndarray, gt_c: np.ndarray) -> tuple[float, tuple]:
    """RMSE of camera centres after Sim(3) alignment of the estimate onto ground truth."""
    s, R, t = umeyama(est_c, gt_c)
    aligned = (s * (R @ est_c.T)).T + t
    return float(np.sqrt(np.mean(np.sum((aligned - gt_c) ** 2, axis=1)))), (s, R, t)
