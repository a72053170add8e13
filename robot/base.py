"""The Robot interface every driver implements (LeRobot-like), with safety built in.

A robot is a camera on a grabber on something that moves it. :meth:`Robot.send_action` is the
only way to move it and it is concrete here: the action passes the robot's :class:`SafetyLayer`
(clips, workspace, arming, e-stop), the driver is told the resulting absolute target, and the
action actually sent is returned. Drivers implement the underscore hooks only.

Example::

    from robot.drivers import make_robot
    with make_robot("sim", {"task": "push"}) as robot:     # connect() ... disconnect()
        robot.begin_episode(seed=3, split="heldout")       # simulated robots only
        robot.arm("alice")
        obs = robot.get_observation()                       # image, gripper, pose, stamps
        sent = robot.send_action(Action(dx=np.array([0, 0, 0.01])), period_s=0.1)
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from core.action import ACTION_LAYOUT, Action
from robot.safety import Command, Refused, SafetyLayer, SafetyLimits

__all__ = ["Features", "Observation", "Refused", "Robot", "RobotConfig", "RobotError", "RobotFault"]


class RobotError(RuntimeError):
    """A driver could not do what it was asked (connection, SDK error code, unreachable target)."""


class RobotFault(RobotError):
    """The robot is in a fault state; it refuses motion until the fault is reset."""


@dataclass
class RobotConfig:
    """What every robot has; each driver subclasses it with its own fields."""

    name: str = "robot"
    rate_hz: float = 10.0  # the control rate when an episode does not say
    safety: SafetyLimits = field(default_factory=SafetyLimits)

    @classmethod
    def from_dict(cls, d: dict | None) -> RobotConfig:
        d = dict(d or {})
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"{cls.__name__} has no fields {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}"
            )
        if "safety" in d and not isinstance(d["safety"], SafetyLimits):
            d["safety"] = SafetyLimits.from_dict(d["safety"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Features:
    """What a robot observes and accepts, known before connecting."""

    image_shape: tuple[int, int, int]  # (H, W, 3) uint8 RGB
    action_layout: tuple[str, ...] = ACTION_LAYOUT
    pose_frame: str = "camera-to-world, OpenCV camera frame, metres"
    joints: tuple[str, ...] = ()
    simulated: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Observation:
    image: np.ndarray  # (H, W, 3) uint8 RGB from the grabber's camera
    gripper: int  # 1 closed, 0 open (as last commanded or measured)
    pose: tuple[np.ndarray, np.ndarray]  # measured camera-to-world (R, c)
    stamp: float  # time.monotonic() when the image was captured: actions are stamped from it
    wall_time: float  # time.time() at capture, for logs
    joints: np.ndarray | None = None  # radians, where the robot has joints
    extra: dict[str, Any] = field(default_factory=dict)


class Robot(ABC):
    """A robot driver behind one safety layer. Subclasses implement the ``_`` hooks."""

    name: ClassVar[str] = "robot"
    config_class: ClassVar[type[RobotConfig]] = RobotConfig

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.config = config or self.config_class()
        self.safety = SafetyLayer(self.config.safety)
        self.fault: str | None = None
        self.connected = False
        self.last_sent: Action | None = None
        self.last_command: Command | None = None
        self.last_timing: dict[str, float] = {}
        self.estop_stopped_at: float | None = None  # monotonic time the driver confirmed the e-stop
        self._estop_event = threading.Event()

    # --- the interface ---------------------------------------------------------------------------

    @property
    @abstractmethod
    def features(self) -> Features: ...

    def connect(self) -> None:
        if not self.connected:
            self._connect()
            self.connected = True

    def disconnect(self) -> None:
        if self.connected:
            try:
                self._disconnect()
            finally:
                self.connected = False
                self.safety.disarm("disconnected")

    def get_observation(self) -> Observation:
        self._require_connected()
        return self._observe()

    def send_action(
        self, action: Action, period_s: float | None = None, step: int | None = None, wait: bool = True
    ) -> Action:
        """Move by ``action`` over one control period; returns the action actually sent.

        ``wait``: return once the motion is done (stepwise control) or at once (streaming, where
        the driver supports it). Raises :class:`Refused` (safety) or :class:`RobotFault`.
        """
        self._require_connected()
        if self.fault:
            why = f"robot in fault: {self.fault}; reset the fault and arm again"
            self.safety.record(step, "refused", why)
            raise RobotFault(why)
        period = period_s or 1.0 / self.config.rate_hz
        t0 = time.perf_counter()
        cmd = self.safety.filter(action, self._reference_pose(), period, step)
        t1 = time.perf_counter()
        self.safety.in_motion = True  # a blocking move is not silence: the watchdog waits for it
        try:
            self._move(cmd, period, wait)
        finally:
            self.safety.in_motion = False
            self.safety.last_command_time = time.monotonic()
        self.last_timing = {"safety_s": t1 - t0, "command_s": time.perf_counter() - t1}
        self.last_command, self.last_sent = cmd, cmd.sent
        return cmd.sent

    def hold(self, period_s: float | None = None) -> None:
        """Stay where commanded for a period (a dropped action, a watchdog hold)."""
        self._require_connected()
        self._hold(period_s or 1.0 / self.config.rate_hz)
        self.safety.idle()

    def arm(self, who: str = "operator") -> None:
        if self.fault:
            raise RobotFault(f"robot in fault: {self.fault}; reset the fault before arming")
        self.safety.arm(who)

    def disarm(self, why: str = "operator") -> None:
        self.safety.disarm(why)

    def emergency_stop(self, why: str = "e-stop") -> float:
        """Stop now, from any thread; returns the monotonic time of the request."""
        t = time.monotonic()
        self.estop_stopped_at = None
        self.safety.estop(why)
        self._estop_event.set()
        if self.connected:
            self._emergency_stop()
        return t

    def stop(self, kind: str = "operator_stop", why: str = "", step: int | None = None) -> None:
        """A controlled stop that needs an operator to arm again (kinds: ``robot.safety.STOPS``)."""
        self.safety.stop(kind, why, step)
        if self.connected:
            self._stop()

    def set_fault(self, why: str) -> None:
        """Put the robot in fault (an SDK error, a lost camera): it stops and refuses motion."""
        if self.fault is None:
            self.fault = why
            self.safety.stop("fault", why)
            if self.connected:
                try:
                    self._stop()
                except Exception:  # noqa: BLE001 - already in fault; the stop is best effort
                    pass

    def reset_fault(self, who: str = "operator") -> None:
        """Clear fault and e-stop; the robot stays disarmed until armed."""
        if self.connected:
            self._reset_fault()
        self.fault = None
        self._estop_event.clear()
        self.safety.reset(who)

    def watchdog_tick(self, now: float | None = None, step: int | None = None) -> str:
        """Called by a monitor thread: hold, then stop, a robot that gets no fresh command."""
        verdict = self.safety.watchdog(now, step)
        if verdict == "stop" and self.connected:
            self._stop()
        elif verdict == "hold" and self.connected:
            self._hold_async()
        return verdict

    # --- episodes (simulation) ------------------------------------------------------------------

    def begin_episode(
        self,
        seed: int | None = None,
        split: str = "train",
        task: str | None = None,
        start: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Prepare an episode; a simulated robot builds the scene, a real one does nothing."""
        return None

    def privileged_success(self) -> bool | None:
        """Success from privileged state (simulation only); None on a real robot."""
        return None

    def privileged_milestones(self) -> dict | None:
        """The task's partial success so far from privileged state (simulation only: push
        ``reached``, stack ``grasped``, ``sim.demonstrators.Milestones``); None on a real robot.
        The control loop asks after every step."""
        return None

    @property
    def task(self) -> str | None:
        """The task a simulated robot's scene is set up for (None on a real robot)."""
        return None

    # --- context manager --------------------------------------------------------------------------

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    # --- driver hooks -------------------------------------------------------------------------------

    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    @abstractmethod
    def _observe(self) -> Observation: ...

    @abstractmethod
    def _reference_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose actions are applied to (the commanded pose in simulation, the measured one on the arm)."""

    @abstractmethod
    def _move(self, cmd: Command, period_s: float, wait: bool) -> None: ...

    def _hold(self, period_s: float) -> None:
        """Stay put for ``period_s`` (a real arm just stops sending; simulation lets time pass)."""
        return None

    def _hold_async(self) -> None:
        """The watchdog's hold, from the monitor thread (must not touch a simulator's state)."""
        return None

    @abstractmethod
    def _stop(self) -> None:
        """A controlled stop (watchdog, stuck, fault)."""

    @abstractmethod
    def _emergency_stop(self) -> None: ...

    def _reset_fault(self) -> None:
        """Clear the driver's own error state."""
        return None

    def _require_connected(self) -> None:
        if not self.connected:
            raise RobotError(f"{self.name}: connect() first")

    @property
    def estop_requested(self) -> bool:
        return self._estop_event.is_set()
