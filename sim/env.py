"""Closed-loop environment: a policy moves the grabber by relative camera motions.

The action follows DESIGN.md's convention: the motion from this frame to the next in the current
camera frame (metres, and a rotation), plus a gripper command (1 closed, 0 open). Safety limits
(largest step, workspace box for the tool centre point) are enforced here, and ``info`` says
when they cut an action.

Example::

    env = GrabberEnv("push")
    obs = env.reset(seed=3, split="heldout")
    obs, info = env.step(Action(dx=np.array([0, 0, 0.01]), dR=np.eye(3), gripper=1))
    info["success"]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.demonstrators import SUCCESS, start_pose
from sim.record import random_streams
from sim.scene import TABLE_HALF, TABLE_TOP
from sim.tasks import task_scene
from sim.tool import TCP, tool_orientation, camera_centre_for_tcp
from sim.world import World
from core.action import Action
from core.geometry import apply_motion, axis_angle, rotvec


@dataclass
class SafetyLimits:
    max_step_m: float = 0.04
    max_step_rad: float = np.radians(15)
    # where the tool centre point may go: over the table, not into it, not too high
    workspace_lo: tuple[float, float, float] = (-TABLE_HALF[0], -TABLE_HALF[1] - 0.1, TABLE_TOP + 0.025)
    workspace_hi: tuple[float, float, float] = (TABLE_HALF[0], TABLE_HALF[1], TABLE_TOP + 0.45)


@dataclass
class Observation:
    image: np.ndarray  # (H, W, 3) uint8, what the grabber's camera sees
    gripper: int
    step: int
    # privileged state, for evaluation and debugging only (a real robot has none of it)
    tool_pose: tuple[np.ndarray, np.ndarray]
    objects: list[np.ndarray]


class GrabberEnv:
    def __init__(self, task: str, *, width: int = 320, height: int = 240, fps: int = 30,
                 limits: SafetyLimits | None = None, max_steps: int = 600) -> None:
        self.task, self.width, self.height, self.fps = task, width, height, fps
        self.limits = limits or SafetyLimits()
        self.max_steps = max_steps
        self.world: World | None = None
        self._steps = 0
        self._R = np.eye(3)
        self._c = np.zeros(3)

    def reset(self, seed: int, split: str = "train", start: tuple[np.ndarray, np.ndarray] | None = None) -> Observation:
        """A new episode; seed ``s`` gives the same scene as ``demoat sim record`` with seed ``s``."""
        if self.world is not None:
            self.world.close()
        rs = random_streams(seed)
        spec = task_scene(rs["scene"], self.task, split)
        self.world = World(spec, width=self.width, height=self.height, fps=self.fps)
        self.world.settle(5)
        if start is None:
            p = start_pose(rs["hand"])
            R = tool_orientation(p.yaw, p.pitch, p.roll)
            start = (R, camera_centre_for_tcp(R, p.tcp))
        self._R, self._c = np.asarray(start[0], dtype=float), np.asarray(start[1], dtype=float)
        self.world.set_tool_pose(self._R, self._c)
        self._steps = 0
        return self._observe()

    def _observe(self) -> Observation:
        w = self.world
        return Observation(
            image=w.render(),
            gripper=int(w.gripper_closed),
            step=self._steps,
            tool_pose=w.tool_pose(),
            objects=[w.object_position(i) for i in range(len(w.spec.objects))],
        )

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose the controller has commanded (the tool follows it within millimetres)."""
        return self._R.copy(), self._c.copy()

    def step(self, action: Action) -> tuple[Observation, dict]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        clipped = []
        dx = np.asarray(action.dx, dtype=float)
        n = float(np.linalg.norm(dx))
        if n > self.limits.max_step_m:
            dx = dx * (self.limits.max_step_m / n)
            clipped.append("max_step_m")
        dR = np.asarray(action.dR, dtype=float)
        w = rotvec(dR)
        angle = float(np.linalg.norm(w))
        if angle > self.limits.max_step_rad:
            dR = axis_angle(w, self.limits.max_step_rad)
            clipped.append("max_step_rad")
        R, c = apply_motion(self._R, self._c, dx, dR)
        tcp = c + R @ TCP
        lo, hi = np.array(self.limits.workspace_lo), np.array(self.limits.workspace_hi)
        safe = np.clip(tcp, lo, hi)
        if not np.allclose(safe, tcp):
            c = c + (safe - tcp)
            clipped.append("workspace")
        self._R, self._c = R, c
        self.world.advance(R, c, bool(action.gripper))
        self._steps += 1
        obs = self._observe()
        info = {
            "success": SUCCESS[self.task](self.world),
            "clipped": clipped,
            "done": self._steps >= self.max_steps,
        }
        return obs, info

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None
