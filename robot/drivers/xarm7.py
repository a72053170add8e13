"""``xarm7``: the real UFACTORY xArm7 carrying the grabber, through ``xarm-python-sdk``.

- Connect: ``XArmAPI(ip, is_radian=False, do_not_open=True)`` → ``connect`` → error/warning
  callback → ``clean_error``/``clean_warn`` → ``motion_enable(True)`` → the grabber's camera as
  the TCP offset → collision sensitivity → reduced mode (a TCP boundary and a TCP speed cap, fence
  on) → ``set_mode`` → ``set_state(0)``. All of it before any policy runs; a non-zero SDK code
  aborts the connection.
- Motion: the safety layer applies the camera-frame action to the *measured* pose
  (``get_position``) and the driver sends the resulting absolute pose. The SDK's relative mode is
  never used: older firmware chains relative roll/pitch/yaw, which is not a tool-frame rotation.
- Units: the SDK speaks millimetres and degrees, and roll/pitch/yaw are fixed-axis X-Y-Z angles,
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``; everything else here is metres and radians.
- The grabber: a tool GPIO line (``set_tgpio_digital``) or Modbus RTU frames on the tool port.
- The camera: OpenCV capture with capture timestamps (``robot.camera``).
- The SDK's error and warning callback puts the robot in fault: it stops and refuses motion.

Example::

    robot = XArm7Robot(XArm7Config(ip="192.168.1.185", camera_device=0))
    with robot:
        robot.arm("alice")
        robot.send_action(Action(dx=np.array([0, 0, 0.01])), period_s=0.1)
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.geometry import rot_x, rot_y, rot_z
from robot.base import Features, Observation, Robot, RobotConfig, RobotError
from robot.camera import Camera, OpenCVCamera
from robot.safety import Command, SafetyLimits

JOINTS = tuple(f"joint{i}" for i in range(1, 8))
STATE_READY, STATE_PAUSE, STATE_STOP = 0, 3, 4
MODE_POSITION, MODE_SERVO = 0, 1


# --- units and angles -----------------------------------------------------------------------------


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """xArm's fixed-axis roll/pitch/yaw (radians): ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`matrix_from_rpy` (pitch in [-π/2, π/2])."""
    pitch = math.asin(-float(np.clip(R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1 - 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: only roll ± yaw is defined; put it all in yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return roll, pitch, yaw


def pose_from_xarm(p: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """``[x, y, z (mm), roll, pitch, yaw (deg)]`` → ``(R, c)`` in metres."""
    x, y, z, r, pt, yw = (float(v) for v in p[:6])
    return matrix_from_rpy(*np.radians([r, pt, yw])), np.array([x, y, z]) / 1000.0


def xarm_from_pose(R: np.ndarray, c: np.ndarray) -> list[float]:
    """``(R, c)`` in metres → ``[x, y, z (mm), roll, pitch, yaw (deg)]``."""
    return [*(np.asarray(c, dtype=float) * 1000.0).tolist(), *np.degrees(rpy_from_matrix(R)).tolist()]


# --- configuration ----------------------------------------------------------------------------------


def xarm_safety_limits() -> SafetyLimits:
    """A box in front of the arm's base for the grabber's TCP and fingertips (base frame, metres).

    The base stands on the table (z = 0 is its top): every tool point stays 5 mm above it. (A floor
    at 2 cm for the TCP alone, the default before, let the tilted fingertips 6 mm into the table.)
    """
    return SafetyLimits(workspace_lo=(0.2, -0.4, 0.005), workspace_hi=(0.75, 0.4, 0.55), max_speed_m_s=0.25)


@dataclass
class XArm7Config(RobotConfig):
    name: str = "xarm7"
    ip: str = "192.168.1.185"
    # where the grabber's camera (our pose frame) sits on the flange: x, y, z (mm), roll, pitch, yaw (deg)
    camera_in_flange: tuple[float, ...] = (0.0, 0.0, 120.0, 0.0, 0.0, 0.0)
    motion: str = "position"  # "position": set_position (mode 0); "servo": set_servo_cartesian (mode 1)
    speed_mm_s: float = 150.0
    accel_mm_s2: float = 1500.0
    move_timeout_s: float = 5.0
    reduced_tcp_speed_mm_s: float = 250.0  # the arm's own cap, below the safety layer's as a second line
    # [x_max, x_min, y_max, y_min, z_max, z_min] mm for the arm's TCP (the camera); None: the
    # safety workspace grown by the camera's distance to the farthest tool point
    tcp_boundary_mm: tuple[float, ...] | None = None
    collision_sensitivity: int = 3  # 0..5
    gripper_io: str = "tgpio"  # "tgpio" or "modbus"
    gripper_ionum: int = 0
    gripper_close_value: int = 1
    modbus_baud: int = 115200
    modbus_close: tuple[int, ...] = ()  # the grabber actuator's frames (bytes), as its manual gives
    modbus_open: tuple[int, ...] = ()
    camera_device: int | str = 0
    camera_width: int = 640
    camera_height: int = 480
    safety: SafetyLimits = field(default_factory=xarm_safety_limits)

    def boundary_mm(self) -> list[float]:
        if self.tcp_boundary_mm is not None:
            return [float(v) for v in self.tcp_boundary_mm]
        grow = self.safety.reach_m()
        lo = np.asarray(self.safety.workspace_lo) - grow
        hi = np.asarray(self.safety.workspace_hi) + grow
        return [float(v) * 1000 for v in (hi[0], lo[0], hi[1], lo[1], hi[2], lo[2])]


# --- the driver -------------------------------------------------------------------------------------


def _default_api(ip: str) -> Any:
    from xarm.wrapper import XArmAPI  # only where the real arm is used

    return XArmAPI(ip, is_radian=False, do_not_open=True)


class XArm7Robot(Robot):
    name = "xarm7"
    config_class = XArm7Config

    def __init__(
        self,
        config: XArm7Config | None = None,
        *,
        api_factory: Callable[[str], Any] | None = None,
        camera: Camera | None = None,
    ) -> None:
        super().__init__(config)
        if self.config.motion not in ("position", "servo"):
            raise ValueError("motion must be 'position' or 'servo'")
        if self.config.gripper_io not in ("tgpio", "modbus"):
            raise ValueError("gripper_io must be 'tgpio' or 'modbus'")
        self._api_factory = api_factory or _default_api
        self._camera = camera
        self.api: Any = None
        self.gripper = 0
        self._paused = False
        self._lock = threading.Lock()

    @property
    def features(self) -> Features:
        c = self.config
        return Features(
            image_shape=(c.camera_height, c.camera_width, 3),
            joints=JOINTS,
            pose_frame="camera-to-base, OpenCV camera frame, metres",
        )

    # --- connection --------------------------------------------------------------------------------

    def _call(self, what: str, code: Any) -> Any:
        """SDK calls return a code (or ``(code, value)``); anything but 0 is an error."""
        value = None
        if isinstance(code, tuple):
            code, value = code[0], code[1] if len(code) > 1 else None
        if code not in (0, None):
            raise RobotError(f"xArm {what} failed with code {code}")
        return value

    def _connect(self) -> None:
        c = self.config
        api = self._api_factory(c.ip)
        self.api = api
        try:
            self._call("connect", api.connect())
            api.register_error_warn_changed_callback(self._on_error_warn)
            self._call("clean_error", api.clean_error())
            self._call("clean_warn", api.clean_warn())
            self._call("motion_enable", api.motion_enable(enable=True))
            self._call("set_tcp_offset", api.set_tcp_offset(list(c.camera_in_flange), is_radian=False))
            self._call("set_collision_sensitivity", api.set_collision_sensitivity(int(c.collision_sensitivity)))
            self._call("set_reduced_tcp_boundary", api.set_reduced_tcp_boundary(c.boundary_mm()))
            self._call("set_reduced_max_tcp_speed", api.set_reduced_max_tcp_speed(float(c.reduced_tcp_speed_mm_s)))
            self._call("set_fence_mode", api.set_fence_mode(True))
            self._call("set_reduced_mode", api.set_reduced_mode(True))
            if c.gripper_io == "modbus":
                self._call("set_tgpio_modbus_baudrate", api.set_tgpio_modbus_baudrate(int(c.modbus_baud)))
            self._call("set_mode", api.set_mode(MODE_SERVO if c.motion == "servo" else MODE_POSITION))
            self._call("set_state", api.set_state(STATE_READY))
            if self._camera is None:
                self._camera = OpenCVCamera(c.camera_device, c.camera_width, c.camera_height)
            self._camera.open()
        except Exception:
            self._close_api()
            raise

    def _close_api(self) -> None:
        if self.api is not None:
            try:
                self.api.release_error_warn_changed_callback(self._on_error_warn)
            finally:
                self.api.disconnect()

    def _disconnect(self) -> None:
        try:
            if self._camera is not None:
                self._camera.close()
        finally:
            self._close_api()

    def _on_error_warn(self, data: dict) -> None:
        """The SDK's callback (its report thread): any error or warning is a fault."""
        err, warn = int(data.get("error_code") or 0), int(data.get("warn_code") or 0)
        if err:
            self.set_fault(f"xArm error code {err}")
        elif warn:
            self.set_fault(f"xArm warning code {warn}")

    # --- observation and motion ----------------------------------------------------------------------

    def measured_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return pose_from_xarm(self._call("get_position", self.api.get_position(is_radian=False)))

    def _observe(self) -> Observation:
        image, stamp, wall = self._camera.read()
        pose = self.measured_pose()
        joints = self._call("get_servo_angle", self.api.get_servo_angle(is_radian=True))
        return Observation(
            image=image,
            gripper=self.gripper,
            pose=pose,
            stamp=stamp,
            wall_time=wall,
            joints=np.asarray(joints[:7], dtype=float) if joints is not None else None,
        )

    def _reference_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.measured_pose()  # never chain commands: the arm's own reading is the truth

    def _move(self, cmd: Command, period_s: float, wait: bool) -> None:
        c = self.config
        pose = xarm_from_pose(cmd.R, cmd.c)
        with self._lock:
            if self._paused:
                self._call("set_state", self.api.set_state(STATE_READY))
                self._paused = False
            if cmd.gripper != self.gripper:
                self._set_gripper(cmd.gripper)
            if c.motion == "servo":
                code = self.api.set_servo_cartesian(pose, speed=c.speed_mm_s, mvacc=c.accel_mm_s2, is_radian=False)
            else:
                x, y, z, roll, pitch, yaw = pose
                code = self.api.set_position(
                    x=x,
                    y=y,
                    z=z,
                    roll=roll,
                    pitch=pitch,
                    yaw=yaw,
                    speed=c.speed_mm_s,
                    mvacc=c.accel_mm_s2,
                    relative=False,
                    is_radian=False,
                    wait=wait,
                    timeout=c.move_timeout_s,
                )
        try:
            self._call("move", code)
        except RobotError as e:
            self.set_fault(str(e))
            raise

    def _set_gripper(self, closed: int) -> None:
        c = self.config
        if c.gripper_io == "tgpio":
            value = c.gripper_close_value if closed else 1 - c.gripper_close_value
            self._call("set_tgpio_digital", self.api.set_tgpio_digital(c.gripper_ionum, value))
        else:
            frame = list(c.modbus_close if closed else c.modbus_open)
            if not frame:
                raise RobotError("gripper_io is modbus but modbus_close/modbus_open frames are not configured")
            self._call("getset_tgpio_modbus_data", self.api.getset_tgpio_modbus_data(frame))
        self.gripper = int(closed)

    def _hold_async(self) -> None:
        with self._lock:
            self.api.set_state(STATE_PAUSE)
            self._paused = True

    def _stop(self) -> None:
        self.api.set_state(STATE_STOP)

    def _emergency_stop(self) -> None:
        self.api.emergency_stop()
        self.estop_stopped_at = time.monotonic()

    def _reset_fault(self) -> None:
        c = self.config
        self._call("clean_error", self.api.clean_error())
        self._call("clean_warn", self.api.clean_warn())
        self._call("motion_enable", self.api.motion_enable(enable=True))
        self._call("set_mode", self.api.set_mode(MODE_SERVO if c.motion == "servo" else MODE_POSITION))
        self._call("set_state", self.api.set_state(STATE_READY))
        self._paused = False
