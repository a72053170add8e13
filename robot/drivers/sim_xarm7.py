"""``sim-xarm7``: the grabber on a simulated xArm7 (``sim.xarm7``) behind the Robot interface.

The same scenes as ``sim``; the hand is moved through the arm's differential IK, so reach, joint
limits and joint speed apply as on the real arm. A target out of reach is refused: the arm does
not move, the refusal is recorded as a safety event, and ``send_action`` raises
:class:`robot.base.RobotError`.

Example::

    with SimXArm7Robot(SimXArm7Config(task="push")) as robot:
        robot.begin_episode(seed=3, split="heldout")
        robot.get_observation().joints     # seven angles, radians
"""

from __future__ import annotations

from dataclasses import dataclass

from robot.base import Features, Observation, RobotError
from robot.drivers.sim import SimConfig, SimRobot
from robot.safety import Command
from sim.xarm7 import JOINT_RANGES, OutOfReach, XArm7GrabberEnv


@dataclass
class SimXArm7Config(SimConfig):
    name: str = "sim-xarm7"


class SimXArm7Robot(SimRobot):
    name = "sim-xarm7"
    config_class = SimXArm7Config

    @property
    def features(self) -> Features:
        c = self.config
        return Features(
            image_shape=(c.height, c.width, 3), joints=tuple(f"joint{i}" for i in range(1, 8)), simulated=True
        )

    def _make_env(self) -> XArm7GrabberEnv:
        c = self.config
        return XArm7GrabberEnv(c.task, width=c.width, height=c.height, fps=c.fps, look=c.look)

    def begin_episode(self, seed=None, split="train", task=None, start=None) -> None:
        try:
            super().begin_episode(seed, split, task, start)
        except OutOfReach as e:
            raise RobotError(str(e)) from e

    def _observe(self) -> Observation:
        obs = super()._observe()
        obs.joints = self._sim(self.env.joints)
        obs.extra["joint_ranges"] = JOINT_RANGES.tolist()
        return obs

    def _drive(self, cmd: Command, period_s: float) -> int:
        try:
            return super()._drive(cmd, period_s)
        except OutOfReach as e:
            self.safety.record(None, "out_of_reach", str(e))
            raise RobotError(str(e)) from e
