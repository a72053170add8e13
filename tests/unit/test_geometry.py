"""The pose and action conventions of DESIGN.md, checked on synthetic trajectories."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core import action, geometry, trajectory


def random_rotation(rng):
    return Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()


def synthetic_trajectory(n=40, seed=0):
    rng = np.random.default_rng(seed)
    R = [random_rotation(rng)]
    c = [rng.normal(size=3)]
    for _ in range(n - 1):
        R.append(R[-1] @ geometry.axis_angle(rng.normal(size=3), rng.uniform(0, 0.1)))
        c.append(c[-1] + rng.normal(scale=0.05, size=3))
    return np.array(R), np.array(c)


def test_quaternion_orders_match_scipy_and_colmap():
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = random_rotation(rng)
        q_xyzw = geometry.quat_xyzw_from_matrix(R)
        ref = Rotation.from_matrix(R).as_quat()  # scipy: scalar-last
        assert np.allclose(q_xyzw, ref) or np.allclose(q_xyzw, -ref)
        assert np.allclose(geometry.matrix_from_quat_wxyz(geometry.xyzw_to_wxyz(q_xyzw)), R)
        assert geometry.quat_wxyz_from_matrix(R)[0] >= 0


def test_colmap_cam_from_world_conversion():
    rng = np.random.default_rng(2)
    R_wc, c = random_rotation(rng), rng.normal(size=3)
    R_cw = R_wc.T
    t_cw = -R_cw @ c
    R2, c2 = geometry.camera_to_world_from_colmap(geometry.quat_wxyz_from_matrix(R_cw), t_cw)
    assert np.allclose(R2, R_wc) and np.allclose(c2, c)
    assert not np.allclose(t_cw, c), "tvec is not the camera centre"
    # a world point in front of the camera has positive depth in the OpenCV frame
    X = c + R_wc @ np.array([0.1, -0.2, 2.0])
    assert (R_cw @ X + t_cw)[2] == pytest.approx(2.0)


def test_actions_reproduce_the_trajectory():
    R, c = synthetic_trajectory()
    acts = action.actions_from_poses(R, c)
    assert np.linalg.norm(acts.dx, axis=1).max() == pytest.approx(1.0)
    Rt, ct = R[0], c[0]
    for t in range(len(acts.dx)):
        dR = geometry.matrix_from_rot6d(acts.rot6d[t])
        Rt, ct = geometry.apply_motion(Rt, ct, acts.dx[t] * acts.scale, dR)
        assert np.allclose(Rt, R[t + 1], atol=1e-9) and np.allclose(ct, c[t + 1], atol=1e-9)


def test_action_is_expressed_in_camera_frame_t():
    # moving along the camera's own forward axis is +z whatever the world orientation
    R0 = geometry.rot_z(0.7) @ geometry.rot_x(-1.2)
    c0 = np.zeros(3)
    c1 = c0 + R0[:, 2] * 0.3
    dx, dR = geometry.relative_motion(R0, c0, R0, c1)
    assert np.allclose(dx, [0, 0, 0.3]) and np.allclose(dR, np.eye(3))
    # yaw right by 10° about the camera's y (down) axis
    R1 = R0 @ geometry.rot_y(np.radians(10))
    _, dR = geometry.relative_motion(R0, c0, R1, c0)
    assert np.allclose(dR, geometry.rot_y(np.radians(10)))


def test_rot6d_layout_and_gram_schmidt():
    R = geometry.rot_z(0.3) @ geometry.rot_x(0.2)
    r6 = geometry.rot6d_from_matrix(R)
    assert np.allclose(r6, [R[0, 0], R[1, 0], R[2, 0], R[0, 1], R[1, 1], R[2, 1]])
    noisy = r6 + np.random.default_rng(0).normal(scale=1e-3, size=6)
    back = geometry.matrix_from_rot6d(noisy)
    assert np.allclose(back @ back.T, np.eye(3), atol=1e-9) and np.linalg.det(back) == pytest.approx(1)
    assert geometry.rotation_angle(back.T @ R) < 3e-3


def test_flip_matches_a_mirrored_world():
    # Mirror the whole world about the camera-0 y-z plane: trajectories of the mirrored world
    # give exactly the flipped actions, per step.
    R, c = synthetic_trajectory(n=10, seed=3)
    F = action.FLIP
    M = R[0] @ F @ R[0].T  # world-frame mirror through camera 0's x axis
    Rm = np.array([M @ Ri @ F for Ri in R])  # mirrored camera, re-handed by F
    cm = np.array([c[0] + M @ (ci - c[0]) for ci in c])
    for t in range(len(c) - 1):
        dx, dR = geometry.relative_motion(R[t], c[t], R[t + 1], c[t + 1])
        dxm, dRm = geometry.relative_motion(Rm[t], cm[t], Rm[t + 1], cm[t + 1])
        fdx, fdR = action.flip_action(dx, dR)
        assert np.allclose(fdx, dxm) and np.allclose(fdR, dRm)
        assert np.linalg.det(fdR) == pytest.approx(1.0)


def test_tum_round_trip(tmp_path):
    R, c = synthetic_trajectory(n=5)
    traj = trajectory.Trajectory(stamps=np.arange(5) / 30, R=R, c=c)
    trajectory.write_tum(tmp_path / "t.txt", traj)
    first = (tmp_path / "t.txt").read_text().splitlines()[0].split()
    assert len(first) == 8
    assert np.allclose([float(v) for v in first[4:]], geometry.quat_xyzw_from_matrix(R[0]))
    back = trajectory.read_tum(tmp_path / "t.txt")
    assert np.allclose(back.c, c) and np.allclose(back.R, R, atol=1e-7)


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(4)
    X = rng.normal(size=(30, 3))
    s, R, t = 2.5, random_rotation(rng), rng.normal(size=3)
    Y = (s * (R @ X.T)).T + t
    s2, R2, t2 = trajectory.umeyama(X, Y)
    assert s2 == pytest.approx(s) and np.allclose(R2, R) and np.allclose(t2, t)
    err, _ = trajectory.ate_rmse(X, Y)
    assert err < 1e-9
    assert trajectory.path_length(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 1]])) == pytest.approx(6)


def test_rotvec_inverts_axis_angle():
    for angle in (1e-9, 0.3, 2.0, np.pi - 1e-7):
        axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
        assert np.allclose(geometry.rotvec(geometry.axis_angle(axis, angle)), axis * angle, atol=1e-6)
