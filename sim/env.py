"""Closed-loop environment: the grabber moved by relative camera motions, physics only.

The action follows DESIGN.md's convention: the motion from this frame to the next in the current
camera frame (metres, and a rotation), plus a gripper command (1 closed, 0 open). A control step
lasts its period: at rate f the world advances ``1/f`` s, i.e. ``fps/f`` video frames, with the
target interpolated (position linearly, orientation by slerp) over the frames in between, so a
10 Hz step moves the tool as the three 30 Hz frames it spans did.

Limits are not enforced here: the robot's safety layer (``robot/safety.py``) sits between every
policy and every driver, and this environment is the simulated drivers' physics.

Example::

    env = GrabberEnv("push")
    obs = env.reset(seed=3, split="heldout")
    obs, info = env.step(Action(dx=np.array([0, 0, 0.01]), dR=np.eye(3), gripper=1), duration_s=0.1)
    info["success"], info["frames"]   # (False, 3)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.action import Action
from core.geometry import apply_motion, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from sim.demonstrators import SUCCESS, Milestones, start_pose
from sim.record import random_streams
from sim.scene import LOOKS
from sim.tasks import task_scene
from sim.tool import camera_centre_for_tcp, tool_orientation
from sim.world import World, _slerp

__all__ = ["Action", "GrabberEnv", "Observation", "interpolate_pose"]


@dataclass
class Observation:
    image: np.ndarray  # (H, W, 3) uint8, what the grabber's camera sees
    gripper: int
    step: int
    # privileged state, for evaluation and debugging only (a real robot has none of it)
    tool_pose: tuple[np.ndarray, np.ndarray]
    objects: list[np.ndarray]


def interpolate_pose(start: tuple[np.ndarray, np.ndarray], goal: tuple[np.ndarray, np.ndarray], t: float):
    """The pose a fraction ``t`` of the way from ``start`` to ``goal`` (lerp and slerp).

    >>> R, c = interpolate_pose((np.eye(3), np.zeros(3)), (np.eye(3), np.ones(3)), 0.5); c.tolist()
    [0.5, 0.5, 0.5]
    """
    q0, q1 = quat_wxyz_from_matrix(start[0]), quat_wxyz_from_matrix(goal[0])
    return matrix_from_quat_wxyz(_slerp(q0, q1, t)), start[1] + t * (goal[1] - start[1])


class GrabberEnv:
    """The floating grabber in a task scene; :meth:`move_to` and :meth:`step` advance physics."""

    def __init__(self, task: str, *, width: int = 320, height: int = 240, fps: int = 30, look: str = "studio") -> None:
        if look not in LOOKS:
            raise ValueError(f"look must be one of {', '.join(LOOKS)}, not {look!r}")
        self.task, self.width, self.height, self.fps, self.look = task, width, height, fps, look
        self.world: World | None = None
        self._steps = 0
        self._R = np.eye(3)
        self._c = np.zeros(3)
        self._gripper = 0
        self._milestones = Milestones(task)

    def reset(self, seed: int, split: str = "train", start: tuple[np.ndarray, np.ndarray] | None = None) -> Observation:
        """A new episode; seed ``s`` gives the same scene as ``demoat sim record`` with seed ``s``."""
        if self.world is not None:
            self.world.close()
        rs = random_streams(seed)
        spec = task_scene(rs["scene"], self.task, split, look=self.look)
        self.world = World(spec, width=self.width, height=self.height, fps=self.fps)
        self.world.settle(5)
        self._milestones = Milestones(self.task)
        self._milestones.update(self.world)  # where the objects stood when the episode began
        if start is None:
            start = self.default_start(seed)
        self._R, self._c = np.asarray(start[0], dtype=float), np.asarray(start[1], dtype=float)
        self._gripper = 0
        self.world.set_tool_pose(self._R, self._c)
        self._steps = 0
        return self.observe()

    @staticmethod
    def default_start(seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Where episode ``seed``'s demonstrator starts (the recorder draws the same pose)."""
        p = start_pose(random_streams(seed)["hand"])
        R = tool_orientation(p.yaw, p.pitch, p.roll)
        return R, camera_centre_for_tcp(R, p.tcp)

    def observe(self) -> Observation:
        w = self._world()
        return Observation(
            image=w.render(),
            gripper=int(w.gripper_closed),
            step=self._steps,
            tool_pose=w.tool_pose(),
            objects=[w.object_position(i) for i in range(len(w.spec.objects))],
        )

    _observe = observe  # the name the first callers used

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose the controller has commanded (the tool follows it within millimetres)."""
        return self._R.copy(), self._c.copy()

    def frames_for(self, duration_s: float | None) -> int:
        """Video frames a step of ``duration_s`` spans (at least one; ``None``: one frame)."""
        return 1 if duration_s is None else max(1, round(duration_s * self.fps))

    def move_to(
        self,
        R: np.ndarray,
        c: np.ndarray,
        gripper: int,
        duration_s: float | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> int:
        """Drive the tool to ``(R, c)`` over ``duration_s``; returns the frames advanced.

        ``should_stop`` is asked between frames (an e-stop then halts the tool where it is, within
        one frame rather than one control period).
        """
        w = self._world()
        start = w.hand_pose()
        goal = (np.asarray(R, dtype=float), np.asarray(c, dtype=float))
        n = self.frames_for(duration_s)
        done = 0
        for k in range(1, n + 1):
            if should_stop is not None and should_stop():
                break
            Rk, ck = interpolate_pose(start, goal, k / n)
            w.advance(Rk, ck, bool(gripper))
            done += 1
        self._R, self._c, self._gripper = goal[0].copy(), goal[1].copy(), int(gripper)
        if done < n:  # stopped early: the command is where the hand is, not the goal
            self._R, self._c = w.hand_pose()
        self._steps += 1
        return done

    def hold(self, duration_s: float | None = None) -> int:
        """Let time pass with the tool held where it was commanded."""
        w = self._world()
        for _ in range(self.frames_for(duration_s)):
            w.advance(self._R, self._c, bool(self._gripper))
        return self.frames_for(duration_s)

    def step(self, action: Action, duration_s: float | None = None) -> tuple[Observation, dict]:
        """Apply ``action`` to the commanded pose and move there over ``duration_s`` (no limits)."""
        R, c = apply_motion(self._R, self._c, np.asarray(action.dx, dtype=float), np.asarray(action.dR, dtype=float))
        frames = self.move_to(R, c, int(action.gripper), duration_s)
        return self.observe(), {"success": self.success(), "frames": frames}

    def success(self) -> bool:
        """The task's success test, from privileged state."""
        return bool(SUCCESS[self.task](self._world()))

    def milestones(self) -> dict:
        """The paper's partial success so far (``sim.demonstrators.Milestones``), from privileged
        state: call it after each step; it keeps the most the object moved (push) or rose (stack)."""
        return self._milestones.update(self._world())

    def _world(self) -> World:
        if self.world is None:
            raise RuntimeError("call reset() before using the environment")
        return self.world

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None
