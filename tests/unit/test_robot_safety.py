"""The safety layer: each limit clips and is recorded, the workspace cannot be left, arming,
e-stop, watchdog and the stuck detector; on the pure layer and through the simulated robot."""

import threading
import time

import numpy as np
import pytest

from core.action import Action
from core.geometry import axis_angle, rotation_angle
from robot.control import EpisodeSpec, run_episode
from robot.drivers import make_robot
from robot.policies import ConstantPolicy
from robot.safety import Refused, SafetyLayer, SafetyLimits
from sim.tool import tool_orientation

REF = (np.eye(3), np.array([0.0, 0.0, 0.5]))
BIG = dict(workspace_lo=(-5, -5, -5), workspace_hi=(5, 5, 5))


def armed(**limits) -> SafetyLayer:
    s = SafetyLayer(SafetyLimits(**{**BIG, **limits}))
    s.arm("test")
    return s


def kinds(s: SafetyLayer) -> list[str]:
    return [e.kind for e in s.events if e.kind not in ("arm", "disarm", "reset")]


def test_disarmed_refuses_and_records():
    s = SafetyLayer(SafetyLimits(**BIG))
    with pytest.raises(Refused, match="disarmed"):
        s.filter(Action(dx=np.zeros(3)), REF, 0.1, step=4)
    assert s.events[-1].kind == "refused" and s.events[-1].step == 4
    s.arm("alice")
    s.filter(Action(dx=np.zeros(3)), REF, 0.1, step=5)
    s.disarm()
    with pytest.raises(Refused):
        s.filter(Action(dx=np.zeros(3)), REF, 0.1, step=6)


def test_step_limit_clips_translation():
    s = armed(max_step_m=0.03, max_speed_m_s=10, max_accel_m_s2=1e3)
    cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.5])), REF, 0.1, step=2)
    assert np.linalg.norm(cmd.sent.dx) == pytest.approx(0.03) and cmd.clipped == ["max_step_m"]
    assert np.allclose(cmd.c, REF[1] + [0, 0, 0.03])
    assert kinds(s) == ["max_step_m"] and s.events[-1].step == 2


def test_step_limit_clips_rotation():
    s = armed(max_step_rad=np.radians(15), max_angular_speed_rad_s=100)
    cmd = s.filter(Action(dx=np.zeros(3), dR=axis_angle([0, 1, 0], np.radians(60))), REF, 0.1, step=0)
    assert np.degrees(rotation_angle(cmd.sent.dR)) == pytest.approx(15) and "max_step_rad" in cmd.clipped
    axis = cmd.sent.dR - cmd.sent.dR.T
    assert abs(axis[0, 2]) > 0 and abs(axis[0, 1]) < 1e-12  # still about y


def test_speed_caps_depend_on_the_period():
    s = armed(max_step_m=1.0, max_speed_m_s=0.2, max_accel_m_s2=1e3, max_angular_speed_rad_s=1.0)
    cmd = s.filter(Action(dx=np.array([0.05, 0, 0])), REF, 0.1, step=0)  # 0.5 m/s asked
    assert np.linalg.norm(cmd.sent.dx) == pytest.approx(0.02) and cmd.clipped == ["max_speed"]
    cmd = s.filter(Action(dx=np.array([0.002, 0, 0]), dR=axis_angle([0, 0, 1], 0.2)), REF, 0.1, step=1)
    assert rotation_angle(cmd.sent.dR) == pytest.approx(0.1) and cmd.clipped == ["max_angular_speed"]
    assert kinds(s) == ["max_speed", "max_angular_speed"]


def test_acceleration_cap():
    s = armed(max_step_m=1.0, max_speed_m_s=10, max_accel_m_s2=1.0)
    cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.05])), REF, 0.1, step=0)  # 0 → 0.5 m/s in 0.1 s
    assert np.linalg.norm(cmd.sent.dx) == pytest.approx(0.01) and cmd.clipped == ["max_accel"]  # 0.1 m/s
    cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.05])), REF, 0.1, step=1)
    assert np.linalg.norm(cmd.sent.dx) == pytest.approx(0.02)  # 0.2 m/s: one more a·T
    cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.021])), REF, 0.1, step=2)
    assert cmd.clipped == []


def test_workspace_box_confines_the_tool_centre_point():
    s = SafetyLayer(
        SafetyLimits(
            workspace_lo=(-0.2, -0.2, 0.1),
            workspace_hi=(0.2, 0.2, 0.6),
            tcp=(0, 0, 0.3),
            tool_points=(),
            max_speed_m_s=10,
            max_accel_m_s2=1e3,
        )
    )
    s.arm()
    R = np.diag([1.0, -1.0, -1.0])  # looking straight down: the TCP is 0.3 m below the camera
    c = np.array([0.0, 0.0, 0.45])
    for step in range(20):  # keep pushing down
        cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.04])), (R, c), 0.1, step=step)
        c = cmd.c
        assert (c + R @ [0, 0, 0.3])[2] >= 0.1 - 1e-12
    assert "workspace" in cmd.clipped and (c + R @ [0, 0, 0.3])[2] == pytest.approx(0.1)
    assert kinds(s).count("workspace") >= 15


def test_workspace_box_confines_every_tool_point():
    # a tool tilted 50° down: its lowest point is a finger corner, 26 mm below the TCP
    lim = SafetyLimits(workspace_lo=(-1, -1, 0.75), workspace_hi=(1, 1, 1.5), max_speed_m_s=10, max_accel_m_s2=1e3)
    s = SafetyLayer(lim)
    s.arm()
    R = tool_orientation(np.pi / 2, np.radians(50))
    c = np.array([0.0, 0.0, 1.1])
    for step in range(30):  # straight down along the world
        cmd = s.filter(Action(dx=R.T @ np.array([0.0, 0.0, -0.04])), (R, c), 0.1, step=step)
        c = cmd.c
        assert (c + lim.confined_points() @ R.T)[:, 2].min() >= 0.75 - 1e-12
    points = c + lim.confined_points() @ R.T
    assert points[:, 2].min() == pytest.approx(0.75)  # a finger corner rests on the floor
    assert points[0, 2] - 0.75 > 0.02  # and the TCP stays well above it
    assert int(np.argmin(points[:, 2])) > 0
    # the TCP alone would have gone down to the floor itself
    tcp_only = SafetyLayer(SafetyLimits(**{**lim.to_dict(), "tool_points": ()}))
    tcp_only.arm()
    c = np.array([0.0, 0.0, 1.1])
    for step in range(30):
        c = tcp_only.filter(Action(dx=R.T @ np.array([0.0, 0.0, -0.04])), (R, c), 0.1, step=step).c
    assert (c + R @ np.asarray(lim.tcp))[2] == pytest.approx(0.75)


def test_tool_points_round_trip_through_dicts():
    lim = SafetyLimits.from_dict({"tool_points": [[0, 0.06, 0.38], [0.01, 0.06, 0.38]], "workspace_lo": [0, 0, 0]})
    assert lim.tool_points == ((0.0, 0.06, 0.38), (0.01, 0.06, 0.38))
    assert SafetyLimits.from_dict(lim.to_dict()) == lim
    assert lim.reach_m() == pytest.approx(np.linalg.norm([0.01, 0.06, 0.38]))


def test_estop_latches_until_reset():
    s = armed()
    s.estop("button")
    with pytest.raises(Refused, match="e-stopped"):
        s.filter(Action(dx=np.zeros(3)), REF, 0.1)
    with pytest.raises(Refused):
        s.arm()
    s.reset()
    assert s.state == "disarmed"
    s.arm()
    s.filter(Action(dx=np.zeros(3)), REF, 0.1)


def test_watchdog_holds_then_stops():
    s = armed(watchdog_hold_s=0.5, watchdog_stop_s=2.0)
    assert s.watchdog(now=0.0) == "ok"  # never commanded: nothing to watch
    s.filter(Action(dx=np.zeros(3)), REF, 0.1)
    t = s.last_command_time
    assert s.watchdog(now=t + 0.2) == "ok"
    assert s.watchdog(now=t + 0.6) == "hold" and s.state == "holding"
    assert s.watchdog(now=t + 1.0) == "ok"  # held once
    assert s.watchdog(now=t + 2.1) == "stop" and s.state == "stopped:watchdog_stop"
    with pytest.raises(Refused, match="watchdog"):
        s.filter(Action(dx=np.zeros(3)), REF, 0.1)


def test_stuck_detector():
    s = armed(stuck_error_m=0.02, stuck_steps=3)
    far = (np.eye(3), REF[1] + [0.05, 0, 0])
    assert not s.track(REF, far, 1) and not s.track(REF, REF, 2)  # back on track resets the count
    assert not s.track(REF, far, 3) and not s.track(REF, far, 4)
    assert s.track(REF, far, 5) and s.state == "stopped:stuck" and s.events[-1].step == 5


# --- through the simulated robot ---------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_robot():
    robot = make_robot("sim", {"task": "push", "width": 64, "height": 48})
    with robot:
        yield robot


def test_the_workspace_cannot_be_left_in_simulation(sim_robot):
    robot = sim_robot
    robot.reset_fault()
    robot.begin_episode(seed=11, split="train")
    robot.arm("test")
    lim = robot.safety.limits
    for step in range(30):  # straight down along the world, hard
        R, _ = robot.env.commanded_pose()
        sent = robot.send_action(Action(dx=R.T @ np.array([0.0, 0.0, -0.05]), gripper=1), period_s=0.1, step=step)
    R, c = robot.env.commanded_pose()
    points = c + lim.confined_points() @ R.T
    assert points[:, 2].min() == pytest.approx(lim.workspace_lo[2], abs=1e-9) and np.linalg.norm(sent.dx) < 1e-9
    measured = robot.env.world.tcp()
    assert measured[2] > points[0, 2] - 0.003  # the tool itself stayed where it was held
    # the fingers never touched the table
    world = robot.env.world
    m, d = world.model, world.data
    fingers = {m.geom(f"finger_{side}").id for side in ("left", "right")}
    table = m.geom("table_top").id
    touching = [i for i in range(d.ncon) if {d.contact[i].geom1, d.contact[i].geom2} & fingers]
    assert not [i for i in touching if table in (d.contact[i].geom1, d.contact[i].geom2)]
    clips = [e for e in robot.safety.events if e.kind == "workspace"]
    assert clips and {e.step for e in clips} <= set(range(30))


def test_disarmed_sim_robot_does_not_move(sim_robot):
    robot = sim_robot
    robot.reset_fault()
    robot.begin_episode(seed=11, split="train")
    before = robot.env.world.time_frames
    with pytest.raises(Refused):
        robot.send_action(Action(dx=np.array([0.0, 0.0, 0.01])), period_s=0.1)
    assert robot.env.world.time_frames == before
    with pytest.raises(Refused):
        run_episode(
            robot,
            ConstantPolicy(np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 0]),
            EpisodeSpec(seed=11, split="train"),
            "/tmp/never",
        )


class SlowPolicy:
    """Answers quickly a few times, then hangs (a stuck inference server)."""

    def __init__(self, hang_after: int, hang_s: float):
        self.n, self.hang_after, self.hang_s = 0, hang_after, hang_s
        self.config = {
            "task": "push",
            "action_layout": list(ConstantPolicy(np.zeros(10)).config["action_layout"]),
            "median_step_m": 0.01,
        }

    def predict(self, image):
        self.n += 1
        if self.n > self.hang_after:
            time.sleep(self.hang_s)
        return np.r_[0, 0, 0.5, 1, 0, 0, 0, 1, 0, 1.0]


def test_the_watchdog_stops_a_silent_loop(sim_robot, tmp_path):
    robot = sim_robot
    robot.reset_fault()
    robot.safety.limits.watchdog_hold_s, robot.safety.limits.watchdog_stop_s = 0.25, 0.6
    try:
        robot.arm("test")
        result = run_episode(
            robot,
            SlowPolicy(hang_after=3, hang_s=1.0),
            EpisodeSpec(seed=11, split="train", max_steps=20),
            tmp_path / "ep",
        )
    finally:
        robot.safety.limits.watchdog_hold_s, robot.safety.limits.watchdog_stop_s = 0.5, 2.0
    assert result.outcome == "watchdog" and result.steps == 4  # three sent, the fourth refused
    ev = [e.kind for e in robot.safety.events]
    assert ev.index("hold") < ev.index("watchdog_stop")
    assert (tmp_path / "ep" / "summary.json").exists()


def test_an_estop_during_an_episode_stops_within_one_period(sim_robot, tmp_path):
    robot = sim_robot
    robot.reset_fault()
    robot.arm("test")
    period = 0.1
    frames_at_estop = {}

    def on_step(record):
        if record["step"] == 5:  # from another thread, in the middle of the next step's motion

            def press():
                time.sleep(0.002)
                frames_at_estop["request"] = robot.emergency_stop("test button")
                frames_at_estop["frames"] = robot.env.world.time_frames

            threading.Thread(target=press).start()

    result = run_episode(
        robot,
        ConstantPolicy(np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 1], task="push", step_m=0.01),
        EpisodeSpec(seed=11, split="train", max_steps=200, rate_hz=1 / period),
        tmp_path / "ep",
        on_step=on_step,
    )
    assert result.outcome == "estop"
    assert robot.estop_stopped_at - frames_at_estop["request"] < period
    # the world ran on by at most one period's frames after the button
    assert robot.env.world.time_frames - frames_at_estop["frames"] <= round(period * robot.config.fps)
    assert result.summary["estop_latency_s"] < period
    assert result.steps <= 8
    robot.reset_fault()


def test_a_new_episode_starts_the_watchdog_afresh():
    """The time between episodes (records fetched, a scene built) is no silence of a running loop."""
    import time as _time

    from robot.safety import SafetyLayer, SafetyLimits

    s = SafetyLayer(SafetyLimits(watchdog_hold_s=0.05, watchdog_stop_s=0.1))
    s.arm("test")
    s.last_command_time = _time.monotonic() - 1.0  # the last command of the episode before
    s.new_episode()
    assert s.watchdog() == "ok" and s.stopped is None
    s.last_command_time = _time.monotonic() - 1.0
    assert s.watchdog() == "stop"  # within an episode the watchdog still stops a silent loop


def test_the_safety_layers_tool_is_the_simulated_grabber():
    # the layer may not import the simulator, so its numbers are repeated: they must agree
    from robot.safety import GRABBER_FINGER_CORNERS, GRABBER_TCP
    from sim import tool

    assert np.allclose(GRABBER_TCP, tool.TCP)
    fx, fy, fz = tool.FINGER_HALF
    corners = np.asarray(GRABBER_FINGER_CORNERS)
    assert np.allclose(np.abs(corners[:, 0]), tool.FINGER_GAP0 + tool.FINGER_TRAVEL + fx)
    assert np.allclose(sorted(set(corners[:, 1])), [tool.FINGER_Y - fy, tool.FINGER_Y + fy])
    assert np.allclose(corners[:, 2], tool.FINGER_CENTRE_Z + fz)
