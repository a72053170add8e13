"""The xArm7 driver against a fake of the SDK's XArmAPI whose signatures match the installed SDK."""

import inspect
import threading
import time

import numpy as np
import pytest

from core.action import Action
from core.geometry import axis_angle, rot_x, rot_z, rotation_angle
from robot.base import RobotFault
from robot.camera import OpenCVCamera
from robot.drivers.xarm7 import (
    XArm7Config,
    XArm7Robot,
    matrix_from_rpy,
    pose_from_xarm,
    rpy_from_matrix,
    xarm_from_pose,
)
from robot.safety import Refused


class FakeXArmAPI:
    """Records calls; the pose it reports is the last absolute pose it was sent."""

    def __init__(self, port=None, is_radian=False, do_not_open=False, **kwargs):
        self.calls = []
        self.pose = [400.0, 0.0, 500.0, 180.0, 0.0, 0.0]  # mm, degrees
        self.callbacks = []
        self.fail = {}

    def _log(self, name, *args, **kw):
        self.calls.append((name, args, kw))
        return self.fail.get(name, 0)

    def connect(self, port=None, baudrate=None, timeout=None, axis=None, **kwargs):
        return self._log("connect")

    def disconnect(self):
        return self._log("disconnect")

    def register_error_warn_changed_callback(self, callback=None):
        self.callbacks.append(callback)
        self._log("register_error_warn_changed_callback")
        return True

    def release_error_warn_changed_callback(self, callback=None):
        self._log("release_error_warn_changed_callback")
        return True

    def clean_error(self):
        return self._log("clean_error")

    def clean_warn(self):
        return self._log("clean_warn")

    def motion_enable(self, enable=True, servo_id=None):
        return self._log("motion_enable", enable=enable)

    def set_tcp_offset(self, offset, is_radian=None, wait=True, **kwargs):
        return self._log("set_tcp_offset", offset, is_radian=is_radian)

    def set_collision_sensitivity(self, value, wait=True):
        return self._log("set_collision_sensitivity", value)

    def set_reduced_tcp_boundary(self, boundary):
        return self._log("set_reduced_tcp_boundary", boundary)

    def set_reduced_max_tcp_speed(self, speed):
        return self._log("set_reduced_max_tcp_speed", speed)

    def set_fence_mode(self, on):
        return self._log("set_fence_mode", on)

    def set_reduced_mode(self, on):
        return self._log("set_reduced_mode", on)

    def set_tgpio_modbus_baudrate(self, baud):
        return self._log("set_tgpio_modbus_baudrate", baud)

    def set_mode(self, mode=0, detection_param=0):
        return self._log("set_mode", mode)

    def set_state(self, state=0):
        return self._log("set_state", state)

    def get_position(self, is_radian=None):
        self._log("get_position", is_radian=is_radian)
        return 0, list(self.pose)

    def get_servo_angle(self, servo_id=None, is_radian=None, is_real=False):
        self._log("get_servo_angle")
        return 0, [0.0] * 7

    def set_position(
        self,
        x=None,
        y=None,
        z=None,
        roll=None,
        pitch=None,
        yaw=None,
        radius=None,
        speed=None,
        mvacc=None,
        mvtime=None,
        relative=False,
        is_radian=None,
        wait=False,
        timeout=None,
        **kwargs,
    ):
        code = self._log(
            "set_position",
            x=x,
            y=y,
            z=z,
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            relative=relative,
            is_radian=is_radian,
            wait=wait,
            speed=speed,
        )
        if code == 0:
            self.pose = [x, y, z, roll, pitch, yaw]
        return code

    def set_servo_cartesian(
        self, mvpose, speed=None, mvacc=None, mvtime=0, is_radian=None, is_tool_coord=False, **kwargs
    ):
        code = self._log("set_servo_cartesian", mvpose, is_radian=is_radian, is_tool_coord=is_tool_coord)
        self.pose = list(mvpose)
        return code

    def set_tgpio_digital(self, ionum, value, delay_sec=None, sync=True):
        return self._log("set_tgpio_digital", ionum, value)

    def getset_tgpio_modbus_data(
        self, datas, min_res_len=0, host_id=9, is_transparent_transmission=False, use_503_port=False, **kwargs
    ):
        self._log("getset_tgpio_modbus_data", datas)
        return 0, []

    def emergency_stop(self):
        return self._log("emergency_stop")

    def report(self, error_code=0, warn_code=0):
        for cb in self.callbacks:
            cb({"error_code": error_code, "warn_code": warn_code})


class FakeCamera:
    def open(self):
        pass

    def read(self):
        return np.zeros((48, 64, 3), np.uint8), time.monotonic(), time.time()

    def close(self):
        pass


def test_the_fake_matches_the_installed_sdk():
    """A renamed, removed or re-ordered SDK method fails here before it fails on the arm."""
    from xarm.wrapper import XArmAPI

    public = [n for n in vars(FakeXArmAPI) if not n.startswith("_") and n != "report"]
    assert len(public) >= 20
    for name in ["__init__", *public]:
        real = getattr(XArmAPI, name, None)
        assert real is not None, f"XArmAPI has no {name}"
        want = [(p.name, p.kind, p.default) for p in inspect.signature(real).parameters.values()]
        got = [(p.name, p.kind, p.default) for p in inspect.signature(getattr(FakeXArmAPI, name)).parameters.values()]
        assert got == want, f"{name}: fake {got} != SDK {want}"


@pytest.fixture
def arm():
    fakes = []

    def factory(ip):
        fakes.append(FakeXArmAPI(ip, is_radian=False, do_not_open=True))
        return fakes[-1]

    robot = XArm7Robot(
        XArm7Config(ip="10.0.0.7", collision_sensitivity=4, reduced_tcp_speed_mm_s=200),
        api_factory=factory,
        camera=FakeCamera(),
    )
    robot.connect()
    yield robot, fakes[0]
    robot.disconnect()


def test_connect_sets_up_the_arm_before_any_motion(arm):
    robot, api = arm
    names = [c[0] for c in api.calls]
    order = [
        "connect",
        "register_error_warn_changed_callback",
        "clean_error",
        "motion_enable",
        "set_tcp_offset",
        "set_collision_sensitivity",
        "set_reduced_tcp_boundary",
        "set_reduced_max_tcp_speed",
        "set_fence_mode",
        "set_reduced_mode",
        "set_mode",
        "set_state",
    ]
    assert [n for n in names if n in order] == order
    calls = {c[0]: c for c in api.calls}
    assert calls["set_collision_sensitivity"][1] == (4,)
    assert calls["set_reduced_max_tcp_speed"][1] == (200.0,)
    assert calls["set_reduced_mode"][1] == (True,) and calls["set_state"][1] == (0,) and calls["set_mode"][1] == (0,)
    x_max, x_min, y_max, y_min, z_max, z_min = calls["set_reduced_tcp_boundary"][1][0]
    assert x_max > x_min and y_max > y_min and z_max > z_min and x_max > 700  # millimetres, not metres
    assert not any(n.startswith("set_position") for n in names)


def test_units_are_millimetres_and_degrees():
    R, c = pose_from_xarm([100.0, -200.0, 300.0, 90.0, 0.0, 0.0])
    assert np.allclose(c, [0.1, -0.2, 0.3]) and np.allclose(R, rot_x(np.pi / 2))
    # fixed-axis X-Y-Z: R = Rz(yaw) Ry(pitch) Rx(roll)
    R = matrix_from_rpy(np.radians(10), np.radians(20), np.radians(30))
    assert np.allclose(rpy_from_matrix(R), np.radians([10, 20, 30]))
    assert np.allclose(R[:, 0], rot_z(np.radians(30)) @ [np.cos(np.radians(20)), 0, -np.sin(np.radians(20))])
    p = xarm_from_pose(R, np.array([0.5, 0.0, 0.25]))
    assert np.allclose(p, [500, 0, 250, 10, 20, 30])


def test_tool_frame_motion_from_the_measured_pose(arm):
    """Camera pointing down (roll 180°) at (400, 0, 500) mm: 1 cm right and 2 cm forward in the
    camera frame is +x and -z in the base; 10° about the optical axis is yaw -10° (Rx(π)Rz(θ) =
    Rz(-θ)Rx(π)). The command is absolute, never relative."""
    robot, api = arm
    robot.arm("test")
    sent = robot.send_action(Action(dx=np.array([0.01, 0.0, 0.02]), dR=rot_z(np.radians(10)), gripper=0), period_s=0.1)
    move = [c for c in api.calls if c[0] == "set_position"][-1][2]
    assert move["relative"] is False and move["is_radian"] is False
    assert move["x"] == pytest.approx(410) and move["y"] == pytest.approx(0, abs=1e-9)
    assert move["z"] == pytest.approx(480)
    assert abs(move["roll"]) == pytest.approx(180) and move["pitch"] == pytest.approx(0, abs=1e-9)
    assert move["yaw"] == pytest.approx(-10)
    assert np.allclose(sent.dx, [0.01, 0, 0.02]) and rotation_angle(sent.dR) == pytest.approx(np.radians(10))
    # the next step starts from what the arm reports, here moved by someone else by 5 mm
    api.pose = [405.0, 0.0, 480.0, 180.0, 0.0, -10.0]
    robot.send_action(Action(dx=np.zeros(3), dR=np.eye(3)), period_s=0.1)
    move = [c for c in api.calls if c[0] == "set_position"][-1][2]
    assert move["x"] == pytest.approx(405)


def test_gripper_on_the_tool_gpio(arm):
    robot, api = arm
    robot.arm("test")
    robot.send_action(Action(dx=np.zeros(3), gripper=1), period_s=0.1)
    robot.send_action(Action(dx=np.zeros(3), gripper=1), period_s=0.1)
    robot.send_action(Action(dx=np.zeros(3), gripper=0), period_s=0.1)
    assert [c[1] for c in api.calls if c[0] == "set_tgpio_digital"] == [(0, 1), (0, 0)]


def test_estop_calls_the_sdk_emergency_stop(arm):
    robot, api = arm
    robot.arm("test")
    robot.emergency_stop("test")
    assert api.calls[-1][0] == "emergency_stop"
    with pytest.raises(Refused):
        robot.send_action(Action(dx=np.zeros(3)), period_s=0.1)
    assert not any(c[0] == "set_position" for c in api.calls)


def test_an_sdk_error_faults_the_robot_and_refuses_motion(arm):
    robot, api = arm
    robot.arm("test")
    api.report(error_code=22)  # e.g. a self-collision error from the controller
    assert robot.fault and "22" in robot.fault
    assert ("set_state", (4,), {}) in api.calls  # stopped
    with pytest.raises(RobotFault):
        robot.send_action(Action(dx=np.array([0.0, 0.0, 0.01])), period_s=0.1)
    with pytest.raises(RobotFault):
        robot.arm("test")
    assert not any(c[0] == "set_position" for c in api.calls)
    robot.reset_fault("test")
    robot.arm("test")
    robot.send_action(Action(dx=np.array([0.0, 0.0, 0.01])), period_s=0.1)
    assert any(c[0] == "set_position" for c in api.calls)


def test_a_failed_sdk_call_at_connect_aborts():
    def factory(ip):
        api = FakeXArmAPI(ip)
        api.fail["set_reduced_mode"] = 9
        return api

    robot = XArm7Robot(XArm7Config(), api_factory=factory, camera=FakeCamera())
    with pytest.raises(Exception, match="set_reduced_mode"):
        robot.connect()
    assert not robot.connected


def test_servo_motion_uses_absolute_base_coordinates():
    apis = []
    robot = XArm7Robot(
        XArm7Config(motion="servo"),
        api_factory=lambda ip: apis.append(FakeXArmAPI(ip)) or apis[-1],
        camera=FakeCamera(),
    )
    with robot:
        robot.arm("test")
        robot.send_action(Action(dx=np.array([0.0, 0.0, 0.01]), dR=axis_angle([0, 0, 1], 0.0)), period_s=0.05)
    api = apis[0]
    assert ("set_mode", (1,), {}) in api.calls
    mv = [c for c in api.calls if c[0] == "set_servo_cartesian"][-1]
    assert mv[2]["is_tool_coord"] is False and mv[1][0][2] == pytest.approx(490)


def test_camera_frames_carry_their_capture_time():
    class Capture:
        def __init__(self):
            self.n = 0

        def isOpened(self):
            return True

        def set(self, *a):
            return True

        def read(self):
            time.sleep(0.005)
            self.n += 1
            img = np.zeros((8, 8, 3), np.uint8)
            img[..., 0] = self.n % 255  # blue in BGR
            return True, img

        def release(self):
            pass

    cam = OpenCVCamera(0, 8, 8, capture_factory=lambda d: Capture())
    cam.open()
    try:
        rgb1, s1, _ = cam.read()
        time.sleep(0.03)
        rgb2, s2, _ = cam.read()
    finally:
        cam.close()
    assert s2 > s1 and rgb2[0, 0, 2] != rgb1[0, 0, 2] and rgb1[0, 0, 0] == 0  # newest frame, BGR → RGB


def test_the_watchdog_waits_for_a_blocking_move_then_pauses_a_silent_arm(arm):
    robot, api = arm
    robot.safety.limits.watchdog_hold_s = 0.05
    robot.arm("test")
    real = api.set_position

    def slow(*a, **kw):
        time.sleep(0.2)  # the arm takes its time to get there (stepwise: wait=True)
        return real(*a, **kw)

    api.set_position = slow
    ticking, verdicts = True, []

    def tick():
        while ticking:
            verdicts.append(robot.watchdog_tick())
            time.sleep(0.01)

    t = threading.Thread(target=tick)
    t.start()
    try:
        robot.send_action(Action(dx=np.array([0.0, 0.0, 0.01])), period_s=0.1)
        assert "hold" not in verdicts and ("set_state", (3,), {}) not in api.calls
        time.sleep(0.15)  # now silence
    finally:
        ticking = False
        t.join()
    assert "hold" in verdicts and ("set_state", (3,), {}) in api.calls  # paused
    paused_at = max(i for i, c in enumerate(api.calls) if c[:2] == ("set_state", (3,)))
    robot.send_action(Action(dx=np.zeros(3)), period_s=0.1)
    after = [c[:2] for c in api.calls[paused_at:]]
    assert ("set_state", (0,)) in after  # resumed before moving again
    assert after.index(("set_state", (0,))) < max(i for i, c in enumerate(after) if c[0] == "set_position")
