"""The simulated world: physics, the tool driven as a mocap body, rendering, ground truth."""

from __future__ import annotations

import math

import mujoco
import numpy as np

import sim  # noqa: F401  (chooses the GL backend before MuJoCo loads)
from sim.scene import SceneSpec, build_mjcf
from sim.tool import FINGER_TRAVEL, Intrinsics

VISIBLE, OCCLUDED, OUT_OF_FRAME = "visible", "occluded", "out_of_frame"


def _slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (either order; both the same)."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - t) * th) * q0 + math.sin(t * th) * q1) / math.sin(th)


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


class World:
    """One episode's world. Drive the tool with :meth:`advance`, read the camera with :meth:`render`."""

    def __init__(
        self,
        spec: SceneSpec,
        *,
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        physics_dt: float = 0.002,
        samples: int = 2,
    ) -> None:
        self.spec = spec
        self.fps = fps
        self.substeps = max(1, math.ceil(1.0 / (fps * physics_dt)))
        xml, assets = build_mjcf(
            spec, timestep=1.0 / (fps * self.substeps), width=width, height=height, samples=samples
        )
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        self.data = mujoco.MjData(self.model)
        self.intrinsics = Intrinsics.for_size(width, height)
        self.renderer = mujoco.Renderer(self.model, height, width)
        m = self.model
        self._hand = m.body("hand").mocapid[0]
        self._tool_body = m.body("tool").id
        self._tool_qpos = m.joint("tool_free").qposadr[0]
        self._tool_dof = m.joint("tool_free").dofadr[0]
        self._tips = [m.site("tip_left").id, m.site("tip_right").id]
        self._finger_bodies = [m.body("finger_left").id, m.body("finger_right").id]
        self._finger_qpos = [m.joint("finger_left").qposadr[0], m.joint("finger_right").qposadr[0]]
        self._cam = m.camera("grabber").id
        self.gripper_closed = False
        self.time_frames = 0
        mujoco.mj_forward(m, self.data)

    # --- the tool ------------------------------------------------------------------------------

    def set_tool_pose(self, R_wc: np.ndarray, c: np.ndarray) -> None:
        """Place hand and tool at once, at rest (at the start of an episode)."""
        q = _quat_wxyz(R_wc)
        self.data.mocap_pos[self._hand] = c
        self.data.mocap_quat[self._hand] = q
        a = self._tool_qpos
        self.data.qpos[a : a + 3] = c
        self.data.qpos[a + 3 : a + 7] = q
        self.data.qvel[self._tool_dof : self._tool_dof + 6] = 0
        self._set_fingers_now()
        mujoco.mj_forward(self.model, self.data)

    def _set_fingers_now(self) -> None:
        target = 0.0 if self.gripper_closed else FINGER_TRAVEL
        for adr in self._finger_qpos:
            self.data.qpos[adr] = target
        self.data.ctrl[:] = target

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera-to-world ``(R_wc, c)`` of the tool now (the camera is at the tool's origin)."""
        b = self._tool_body
        return self.data.xmat[b].reshape(3, 3).copy(), self.data.xpos[b].copy()

    def hand_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the hand (the mocap target the tool is welded to) is."""
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.data.mocap_quat[self._hand])
        return R.reshape(3, 3), self.data.mocap_pos[self._hand].copy()

    def advance(self, R_wc: np.ndarray, c: np.ndarray, gripper_closed: bool) -> None:
        """Move the tool to ``(R_wc, c)`` over one video frame, stepping physics in between."""
        self.gripper_closed = bool(gripper_closed)
        self.data.ctrl[:] = 0.0 if self.gripper_closed else FINGER_TRAVEL
        p0 = self.data.mocap_pos[self._hand].copy()
        q0 = self.data.mocap_quat[self._hand].copy()
        q1 = _quat_wxyz(R_wc)
        for k in range(1, self.substeps + 1):
            t = k / self.substeps
            self.data.mocap_pos[self._hand] = p0 + t * (np.asarray(c) - p0)
            self.data.mocap_quat[self._hand] = _slerp(q0, q1, t)
            mujoco.mj_step(self.model, self.data)
        # mj_step leaves positions one integration ahead of the kinematics; sync for rendering.
        mujoco.mj_forward(self.model, self.data)
        self.time_frames += 1

    def settle(self, frames: int) -> None:
        R, c = self.hand_pose()
        for _ in range(frames):
            self.advance(R, c, self.gripper_closed)

    # --- what the camera sees ------------------------------------------------------------------

    def render(self) -> np.ndarray:
        self.renderer.update_scene(self.data, camera=self._cam)
        return self.renderer.render()

    def render_blurred(self, since: tuple[np.ndarray, np.ndarray], samples: int = 6) -> np.ndarray:
        """Motion blur: the mean of renders along the motion from pose ``since`` to now.

        Only the tool's pose is swept (kinematics, no physics), then restored.
        """
        a = self._tool_qpos
        saved = self.data.qpos[a : a + 7].copy()
        q0, q1 = _quat_wxyz(since[0]), saved[3:7].copy()
        acc = np.zeros((self.intrinsics.height, self.intrinsics.width, 3))
        for k in range(samples):
            t = (k + 1) / samples
            self.data.qpos[a : a + 3] = since[1] + t * (saved[:3] - since[1])
            self.data.qpos[a + 3 : a + 7] = _slerp(q0, q1, t)
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
            acc += self.render()
        self.data.qpos[a : a + 7] = saved
        mujoco.mj_forward(self.model, self.data)
        return (acc / samples).astype(np.uint8)

    def render_segmentation(self) -> np.ndarray:
        """Per-pixel geom id (-1 for none)."""
        self.renderer.enable_segmentation_rendering()
        try:
            self.renderer.update_scene(self.data, camera=self._cam)
            seg = self.renderer.render()[..., 0].copy()
        finally:
            self.renderer.disable_segmentation_rendering()
        return seg

    def tool_mask(self, dilate_px: int = 6) -> np.ndarray:
        """Where the grabber shows in the image, open or closed (True), grown by ``dilate_px``.

        The tool moves with the camera, so this is one static mask per tool and camera; structure
        from motion must ignore these pixels or the fingers would drag the geometry along.
        """
        tool_bodies = {self._tool_body, *self._finger_bodies}
        saved = self.data.qpos[self._finger_qpos].copy()
        mask = np.zeros((self.intrinsics.height, self.intrinsics.width), dtype=bool)
        for q in (0.0, FINGER_TRAVEL / 2, FINGER_TRAVEL):
            self.data.qpos[self._finger_qpos] = q
            mujoco.mj_kinematics(self.model, self.data)
            seg = self.render_segmentation()
            valid = seg >= 0
            hit = np.zeros_like(mask)
            hit[valid] = np.isin(self.model.geom_bodyid[seg[valid]], list(tool_bodies))
            mask |= hit
        self.data.qpos[self._finger_qpos] = saved
        mujoco.mj_forward(self.model, self.data)
        if dilate_px > 0:
            grown = mask.copy()
            for dy in range(-dilate_px, dilate_px + 1):
                for dx in range(-dilate_px, dilate_px + 1):
                    if dx * dx + dy * dy <= dilate_px * dilate_px:
                        grown |= np.roll(np.roll(mask, dy, 0), dx, 1)
            mask = grown
        return mask

    def project(self, points_world: np.ndarray) -> np.ndarray:
        R, c = self.tool_pose()
        return self.intrinsics.project((np.atleast_2d(points_world) - c) @ R)

    def fingertips(self) -> list[dict]:
        """Both fingertips: pixel position and visibility (visible, occluded, out of frame)."""
        R, c = self.tool_pose()
        out = []
        for site, body in zip(self._tips, self._finger_bodies, strict=True):
            p = self.data.site_xpos[site].copy()
            X = R.T @ (p - c)
            u, v = self.intrinsics.project(X)[0]
            K = self.intrinsics
            if not (X[2] > 0 and 0 <= u <= K.width - 1 and 0 <= v <= K.height - 1):
                vis = OUT_OF_FRAME
            else:
                vis = VISIBLE if self._first_hit_body(c, p) == body else OCCLUDED
            out.append({"u": float(u), "v": float(v), "visibility": vis})
        return out

    def _first_hit_body(self, origin: np.ndarray, target: np.ndarray) -> int:
        geom = np.array([-1], dtype=np.int32)
        groups = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
        d = mujoco.mj_ray(self.model, self.data, origin, target - origin, groups, 1, -1, geom)
        if d < 0 or geom[0] < 0:
            return -1
        return int(self.model.geom_bodyid[geom[0]])

    def finger_travel(self) -> list[float]:
        """How far each finger (left, right) has slid out from closed, metres."""
        return [float(self.data.qpos[a]) for a in self._finger_qpos]

    def set_finger_travel(self, travel: list[float]) -> None:
        """Pose the fingers at once (kinematics only), e.g. to re-render a recorded frame."""
        for a, q in zip(self._finger_qpos, travel, strict=True):
            self.data.qpos[a] = q
        mujoco.mj_forward(self.model, self.data)

    def finger_opening(self) -> float:
        """Distance between the finger pads' inner faces, metres."""
        from sim.tool import FINGER_GAP0, FINGER_HALF

        q = [self.data.qpos[a] for a in self._finger_qpos]
        return float(2 * (FINGER_GAP0 - FINGER_HALF[0]) + q[0] + q[1])

    # --- objects -------------------------------------------------------------------------------

    def object_position(self, index: int) -> np.ndarray:
        return self.data.xpos[self.model.body(f"obj{index}").id].copy()

    def object_rotation(self, index: int) -> np.ndarray:
        return self.data.xmat[self.model.body(f"obj{index}").id].reshape(3, 3).copy()

    def object_half_height(self, index: int) -> float:
        """Half the object's height as it stands now: upright or knocked onto a side."""
        return self.spec.objects[index].vertical_half_extent(self.object_rotation(index))

    def object_in_fingers(self, index: int) -> bool:
        """Both fingers touch the object: it is held (or pinched), not merely near the tool."""
        obj = self.model.body(f"obj{index}").id
        fingers = {self.model.body(f"finger_{side}").id for side in ("left", "right")}
        touching = set()
        for k in range(self.data.ncon):
            c = self.data.contact[k]
            b1, b2 = int(self.model.geom_bodyid[c.geom1]), int(self.model.geom_bodyid[c.geom2])
            if obj in (b1, b2):
                touching.add(b2 if b1 == obj else b1)
        return fingers <= touching

    def object_speed(self, index: int) -> float:
        adr = self.model.joint(f"obj{index}_free").dofadr[0]
        return float(np.linalg.norm(self.data.qvel[adr : adr + 3]))

    def tcp(self) -> np.ndarray:
        return self.data.site_xpos[self.model.site("tcp").id].copy()

    def close(self) -> None:
        self.renderer.close()
