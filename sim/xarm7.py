"""A simulated UFACTORY xArm7 carrying the grabber: kinematics, joint limits, differential IK.

The kinematic chain and joint limits are those of MuJoCo Menagerie's ``ufactory_xarm7/xarm7.xml``
(google-deepmind/mujoco_menagerie, Apache-2.0): link offsets and frame rotations as there, the
joint ranges as there (J2 -118°..120°, J4 -11°..225°, J6 -97°..180°, the others ±360°), capsules
in place of the meshes. Joint speed is capped at 180°/s, the arm's specification.

The grabber's camera sits ``MOUNT_Z`` ahead of the flange with the stick pitched ``MOUNT_PITCH``
(45°) from the flange's axis; the arm's base stands on the table's near edge, facing the table
(``BASE_POS``, turned to face +y), on the demonstrator's side.

Targets are tool (camera) poses. :meth:`XArm7.solve` runs damped least squares with a null-space
pull towards the home posture and clamps to the joint limits; a target it cannot reach within
``REACH_TOL_M`` / ``REACH_TOL_RAD`` is refused. :class:`XArm7GrabberEnv` is the floating-grabber
environment with the hand driven through the arm: each control step solves IK for its goal and
moves the tool along the straight path over the period's frames, one warm-started IK solve per
frame (the simulated grabber follows the flange).

Example::

    arm = XArm7()
    q, ok, err = arm.solve(R_target, c_target, arm.home)
    env = XArm7GrabberEnv("push"); env.reset(seed=3)
"""

from __future__ import annotations

# (sim/__init__ has chosen the GL backend: this module is inside the package)
from collections.abc import Callable

import mujoco
import numpy as np

from core.geometry import rot_x, rotvec
from sim.env import GrabberEnv, Observation, interpolate_pose
from sim.scene import TABLE_TOP

JOINT_RANGES = np.array(
    [
        [-2 * np.pi, 2 * np.pi],
        [-2.059, 2.0944],
        [-2 * np.pi, 2 * np.pi],
        [-0.19198, 3.927],
        [-2 * np.pi, 2 * np.pi],
        [-1.69297, 3.14159],
        [-2 * np.pi, 2 * np.pi],
    ]
)
MAX_JOINT_SPEED = np.pi  # rad/s (180°/s)
HOME = np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0])  # Menagerie's "home" keyframe
MOUNT_Z = 0.12  # camera ahead of the flange along its z axis, metres
# the stick leaves the flange pitched 45° down: demonstrators look 32-65° down, and an in-line
# mount left stack demos' high, steep views at the wrist's limits (7/25 replays reachable, 25/25 with this)
MOUNT_PITCH = np.radians(45)
BASE_POS = np.array([0.0, -0.40, TABLE_TOP])  # the arm's mount: on the table's near edge, facing it
BASE_YAW = np.pi / 2  # the arm's x axis points at the table (+y)
REACH_TOL_M = 0.002
REACH_TOL_RAD = np.radians(1.0)
# IK iterates until this close (the reach test above is looser): residuals would otherwise add up
# step after step when actions are applied to where the tool really is
CONVERGED_M, CONVERGED_RAD = 5e-5, np.radians(0.02)


def _mjcf(base_pos: np.ndarray, base_yaw: float) -> str:
    """The arm in Menagerie's frames (positions and wxyz quaternions copied), capsules for links."""
    q = [np.cos(base_yaw / 2), 0, 0, np.sin(base_yaw / 2)]
    ranges = [f"{lo:.5f} {hi:.5f}" for lo, hi in JOINT_RANGES]

    def cap(a, b, r=0.045):
        return f'<geom type="capsule" fromto="{a} {b}" size="{r}"/>'

    return f"""
<mujoco model="xarm7_grabber">
  <compiler angle="radian"/>
  <worldbody>
    <body name="mount" pos="{base_pos[0]} {base_pos[1]} {base_pos[2]}" quat="{q[0]} {q[1]} {q[2]} {q[3]}">
      <body name="link_base" pos="0 0 .12">
        {cap("0 0 -0.12", "0 0 0.2", 0.06)}
        <body name="link1" pos="0 0 0.267">
          <joint name="joint1" axis="0 0 1" range="{ranges[0]}"/>
          {cap("0 0 -0.05", "0 0 0.05")}
          <body name="link2" quat="1 -1 0 0">
            <joint name="joint2" axis="0 0 1" range="{ranges[1]}"/>
            {cap("0 0 0", "0 -0.293 0")}
            <body name="link3" pos="0 -0.293 0" quat="1 1 0 0">
              <joint name="joint3" axis="0 0 1" range="{ranges[2]}"/>
              {cap("0 0 0", "0.0525 0 0", 0.04)}
              <body name="link4" pos="0.0525 0 0" quat="1 1 0 0">
                <joint name="joint4" axis="0 0 1" range="{ranges[3]}"/>
                {cap("0 0 0", "0.0775 -0.3425 0", 0.04)}
                <body name="link5" pos="0.0775 -0.3425 0" quat="1 1 0 0">
                  <joint name="joint5" axis="0 0 1" range="{ranges[4]}"/>
                  {cap("0 0 -0.04", "0 0 0.04", 0.035)}
                  <body name="link6" quat="1 1 0 0">
                    <joint name="joint6" axis="0 0 1" range="{ranges[5]}"/>
                    {cap("0 0 0", "0.076 0.097 0", 0.035)}
                    <body name="link7" pos="0.076 0.097 0" quat="1 -1 0 0">
                      <joint name="joint7" axis="0 0 1" range="{ranges[6]}"/>
                      <geom type="cylinder" size="0.04 0.01" pos="0 0 0.01"/>
                      <site name="flange"/>
                      <site name="camera" pos="0 0 {MOUNT_Z}"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


class OutOfReach(ValueError):
    """A tool pose the arm cannot reach (beyond its reach or its joint limits)."""


class XArm7:
    """Kinematics of the arm with the grabber's camera as its tool frame (OpenCV axes)."""

    def __init__(self, base_pos: np.ndarray = BASE_POS, base_yaw: float = BASE_YAW) -> None:
        self.model = mujoco.MjModel.from_xml_string(_mjcf(np.asarray(base_pos, dtype=float), base_yaw))
        self.data = mujoco.MjData(self.model)
        self._site = self.model.site("camera").id
        self.lo, self.hi = JOINT_RANGES[:, 0], JOINT_RANGES[:, 1]
        self.home = HOME.copy()
        self.base_pos = np.asarray(base_pos, dtype=float)
        # the camera's axes in the site frame: the stick runs along the flange z; x right, y down
        self._R_site_cam = rot_x(MOUNT_PITCH)
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-to-world ``(R, c)`` at joint angles ``q``."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        R = self.data.site_xmat[self._site].reshape(3, 3) @ self._R_site_cam
        return R.copy(), self.data.site_xpos[self._site].copy()

    def _error(self, q: np.ndarray, R_t: np.ndarray, c_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R, c = self.fk(q)
        return c_t - c, R @ rotvec(R.T @ R_t)  # rotation error in world axes

    def solve(
        self,
        R_t: np.ndarray,
        c_t: np.ndarray,
        q0: np.ndarray,
        iters: int = 200,
        damping: float = 0.02,
        posture_gain: float = 0.05,
        settle: bool = False,
    ) -> tuple[np.ndarray, bool, float]:
        """Joint angles reaching ``(R_t, c_t)`` from ``q0``: ``(q, reached, position error m)``.

        ``settle``: pull towards the home posture on every iteration (a solve from rest, where the
        joints may end anywhere), not only on the first (a control step, where they must not jump).
        """
        q = np.clip(np.asarray(q0, dtype=float).copy(), self.lo, self.hi)
        eye6, eye7 = np.eye(6), np.eye(7)
        for it in range(iters):
            ep, er = self._error(q, R_t, c_t)
            if np.linalg.norm(ep) < CONVERGED_M and np.linalg.norm(er) < CONVERGED_RAD:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site)
            J = np.vstack([self._jacp, self._jacr])
            e = np.concatenate([ep, er])
            JJt = J @ J.T + damping**2 * eye6
            dq = J.T @ np.linalg.solve(JJt, e)
            # redundancy, inside the null space: away from joint limits always; towards the home
            # posture once per solve (per control step): on every iteration it dragged the elbow
            # around, 50° in one step
            nudge = self._limit_push(q)
            if it == 0 or settle:
                nudge = nudge + posture_gain * (self.home - q)
            if nudge.any():
                Jpinv = J.T @ np.linalg.solve(JJt, eye6)
                dq += (eye7 - Jpinv @ J) @ nudge
            step = np.abs(dq).max()
            if step > 0.3:  # keep each iteration local
                dq *= 0.3 / step
            q = np.clip(q + dq, self.lo, self.hi)
        ep, er = self._error(q, R_t, c_t)
        ok = bool(np.linalg.norm(ep) < REACH_TOL_M and np.linalg.norm(er) < REACH_TOL_RAD)
        return q, ok, float(np.linalg.norm(ep))

    def _limit_push(self, q: np.ndarray, margin: float = np.radians(20), gain: float = 0.05) -> np.ndarray:
        """A push away from any joint within ``margin`` of a limit, growing towards it."""
        low = np.clip((self.lo + margin - q) / margin, 0, 1)
        high = np.clip((q - (self.hi - margin)) / margin, 0, 1)
        return gain * (low - high)

    def solve_from_rest(self, R_t: np.ndarray, c_t: np.ndarray) -> tuple[np.ndarray, bool, float]:
        """IK from the home posture and a few others (a far target can trap one start)."""
        best = None
        for dq in _REST_VARIANTS:
            q, ok, err = self.solve(R_t, c_t, self.home + dq, iters=300, settle=True)
            if ok:
                return q, ok, err
            best = best if best is not None and best[2] <= err else (q, ok, err)
        return best


_REST_VARIANTS = [
    np.zeros(7),
    np.r_[0, 0.3, 0, 0.3, 0, 0, 0],
    np.r_[0, -0.2, 0, -0.3, 0, 0.3, 0],
    np.r_[0, 0.5, 0, 0.8, 0, -0.3, 0],
]


class XArm7GrabberEnv(GrabberEnv):
    """:class:`GrabberEnv` with the grabber's hand moved by the simulated xArm7's joints."""

    def __init__(self, task: str, *, arm: XArm7 | None = None, **kw) -> None:
        super().__init__(task, **kw)
        self.arm = arm or XArm7()
        self.q = self.arm.home.copy()

    def reset(self, seed: int, split: str = "train", start=None) -> Observation:
        if start is None:
            start = self.default_start(seed)
        q, ok, err = self.arm.solve_from_rest(start[0], start[1])
        if not ok:
            raise OutOfReach(f"the start pose is out of the arm's reach ({err * 1000:.0f} mm off)")
        self.q = q
        return super().reset(seed, split, start=self.arm.fk(q))

    def reachable(self, R: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, bool, float]:
        return self.arm.solve(R, c, self.q)

    def move_to(
        self,
        R: np.ndarray,
        c: np.ndarray,
        gripper: int,
        duration_s: float | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> int:
        q_goal, ok, err = self.reachable(R, c)
        if not ok:
            raise OutOfReach(f"target out of the arm's reach or joint limits ({err * 1000:.0f} mm off)")
        n = self.frames_for(duration_s)
        w = self._world()
        start, goal = self.arm.fk(self.q), (np.asarray(R, dtype=float), np.asarray(c, dtype=float))
        most = MAX_JOINT_SPEED / self.fps  # per frame
        done = 0
        for k in range(1, n + 1):
            if should_stop is not None and should_stop():
                break
            # the tool moves along the straight path (as the floating grabber does), solved per frame
            Rk, ck = interpolate_pose(start, goal, k / n)
            qk, ok, _ = self.arm.solve(Rk, ck, self.q, iters=50) if k < n else (q_goal, True, 0.0)
            if not ok:  # an awkward intermediate pose: fall back to the joints' straight line
                qk = self.q + (q_goal - self.q) / (n - k + 1)
            dq = qk - self.q
            # the joints move no faster than the arm can: a too-fast step is slowed (the tool lags)
            self.q = self.q + dq * min(1.0, most / max(1e-12, float(np.abs(dq).max())))
            Rq, cq = self.arm.fk(self.q)
            w.advance(Rq, cq, bool(gripper))
            done += 1
        # the command is the goal once reached (as for the floating grabber); where the arm stopped short
        # (an e-stop, a joint speed cap) it is where the arm is
        Rq, cq = self.arm.fk(self.q)
        reached = done == n and np.linalg.norm(cq - goal[1]) < REACH_TOL_M
        self._R, self._c = (goal[0].copy(), goal[1].copy()) if reached else (Rq, cq)
        self._gripper = int(gripper)
        self._steps += 1
        return done

    def joints(self) -> np.ndarray:
        return self.q.copy()
