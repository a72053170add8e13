"""``sim``: the floating grabber of ``sim.env.GrabberEnv`` behind the Robot interface.

The tool goes where it is commanded (through the stiff weld of the simulated hand); a control step
advances the world by its period, the target interpolated over the frames in between.

Example::

    robot = SimRobot(SimConfig(task="stack", width=160, height=120))
    with robot:
        robot.begin_episode(seed=5, split="heldout")
        robot.arm()
        robot.send_action(Action(dx=np.zeros(3), gripper=1), period_s=0.1)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from robot.base import Features, Observation, Robot, RobotConfig, RobotError
from robot.safety import Command, SafetyLimits
from sim.env import GrabberEnv
from sim.scene import TABLE_HALF, TABLE_TOP
from sim.tasks import TASKS
from sim.tool import TCP

T = TypeVar("T")


# how far above the table top the tool's lowest point (a fingertip corner) must stay: not into
# the table. The demonstrators' commanded poses clear it by 2.4 mm or more; the measured tool, which
# sags a little against what it pushes or grips, by 0.1 mm or more (20 push, 2 stack demos), so a
# demonstration replayed is lifted by under a millimetre at a few of its grasp's steps. At no
# clearance a policy that drove on into the table dragged its fingertips along it: the soft contact
# let them sink 3–4 cm and the tool pivoted about them, 30° steeper than commanded within 20 steps
# (welded to the hand, it kept only the hand's position), a state no rigid arm would reach.
FINGER_CLEARANCE_M = 0.002


def sim_safety_limits(finger_clearance_m: float = FINGER_CLEARANCE_M, **overrides) -> SafetyLimits:
    """The simulated table's workspace: over the table, the fingers never into it (at least
    ``finger_clearance_m`` above it), not too high."""
    base = dict(
        workspace_lo=(-TABLE_HALF[0], -TABLE_HALF[1] - 0.1, TABLE_TOP + finger_clearance_m),
        workspace_hi=(TABLE_HALF[0], TABLE_HALF[1], TABLE_TOP + 0.45),
        tcp=tuple(float(v) for v in TCP),
    )
    base.update(overrides)
    return SafetyLimits(**base)


@dataclass
class SimConfig(RobotConfig):
    name: str = "sim"
    task: str = "push"
    width: int = 320
    height: int = 240
    fps: int = 30  # the world's frame rate; a control step spans fps / rate frames
    look: str = "studio"  # the rooms' surfaces (sim.scene.LOOKS): the look the policy was trained in
    safety: SafetyLimits = field(default_factory=sim_safety_limits)


class SimRobot(Robot):
    name = "sim"
    config_class = SimConfig

    def __init__(self, config: SimConfig | None = None) -> None:
        super().__init__(config)
        if self.config.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, not {self.config.task!r}")
        self.env: GrabberEnv | None = None
        self.frames = 0  # world frames advanced this episode (time = frames / fps)
        # MuJoCo's GL context belongs to the thread that made it: every simulator call runs on one
        # thread of our own, whichever thread (control loop, HTTP handler) asks
        self._executor: ThreadPoolExecutor | None = None
        self._moving = False

    @property
    def features(self) -> Features:
        c = self.config
        return Features(image_shape=(c.height, c.width, 3), simulated=True)

    @property
    def task(self) -> str:
        return self.config.task

    def _make_env(self) -> GrabberEnv:
        c = self.config
        return GrabberEnv(c.task, width=c.width, height=c.height, fps=c.fps, look=c.look)

    def _sim(self, fn: Callable[[], T]) -> T:
        if self._executor is None:
            raise RobotError(f"{self.name}: connect() first")
        return self._executor.submit(fn).result()

    def _connect(self) -> None:
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{self.name}-sim")
        self.env = self._sim(self._make_env)

    def _disconnect(self) -> None:
        try:
            if self.env is not None:
                self._sim(self.env.close)
                self.env = None
        finally:
            self._executor.shutdown(wait=True)
            self._executor = None

    def begin_episode(
        self,
        seed: int | None = None,
        split: str = "train",
        task: str | None = None,
        start: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self._require_connected()
        if task is not None and task != self.config.task:
            if task not in TASKS:
                raise ValueError(f"task must be one of {TASKS}, not {task!r}")
            self.config.task = task
            self._sim(self.env.close)
            self.env = self._sim(self._make_env)
        self._sim(lambda: self.env.reset(0 if seed is None else seed, split, start=start))
        self.frames = 0

    def _env(self) -> GrabberEnv:
        if self.env is None or self.env.world is None:
            raise RobotError("no episode: call begin_episode(seed, split) first")
        return self.env

    def _observe(self) -> Observation:
        o = self._sim(lambda: self._env().observe())
        return Observation(
            image=o.image,
            gripper=o.gripper,
            pose=o.tool_pose,
            stamp=time.monotonic(),
            wall_time=time.time(),
            extra={"objects": [p.tolist() for p in o.objects], "sim_time_s": self.frames / self.config.fps},
        )

    def _reference_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._sim(lambda: self._env().commanded_pose())

    def _move(self, cmd: Command, period_s: float, wait: bool) -> None:
        self._moving = True
        try:
            self.frames += self._sim(lambda: self._drive(cmd, period_s))
        finally:
            self._moving = False
            if self.estop_requested and self.estop_stopped_at is None:
                self.estop_stopped_at = time.monotonic()

    def _drive(self, cmd: Command, period_s: float) -> int:
        return self._env().move_to(cmd.R, cmd.c, cmd.gripper, period_s, should_stop=lambda: self.estop_requested)

    def _hold(self, period_s: float) -> None:
        self.frames += self._sim(lambda: self._env().hold(period_s))

    def _stop(self) -> None:
        pass  # nothing moves between commands in simulation

    def _emergency_stop(self) -> None:
        # the frame loop sees the event between frames; when idle the tool is already still
        if not self._moving and self.estop_stopped_at is None:
            self.estop_stopped_at = time.monotonic()

    def privileged_success(self) -> bool:
        return self._sim(lambda: self._env().success())

    def privileged_milestones(self) -> dict:
        return self._sim(lambda: self._env().milestones())

    def on_sim_thread(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` where the simulator lives (tests and benches that inspect the world)."""
        return self._sim(fn)
