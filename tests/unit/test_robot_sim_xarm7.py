"""The grabber on the simulated xArm7: it tracks a commanded tool path and refuses targets out of reach.

Tolerance stated: the arm's tool frame (forward kinematics of the joints it reached) lies within
2 mm and 1° of every commanded target, and the simulated grabber (which follows the flange
through the hand's weld, pushing nothing here) within 6 mm.
"""

import numpy as np
import pytest

from core.action import Action
from core.geometry import axis_angle, rotation_angle
from robot.base import RobotError
from robot.drivers import make_robot
from sim.xarm7 import JOINT_RANGES, XArm7


@pytest.fixture(scope="module")
def robot():
    r = make_robot("sim-xarm7", {"task": "push", "width": 64, "height": 48})
    with r:
        yield r


def test_tracks_a_commanded_tool_path(robot):
    robot.begin_episode(seed=11, split="train")
    robot.arm("test")
    env = robot.env
    R0, c0 = env.commanded_pose()
    worst_arm = worst_rot = worst_tool = 0.0
    for k in range(30):  # a 5 cm circle in the image plane, turning about the optical axis
        a0, a1 = 2 * np.pi * k / 30, 2 * np.pi * (k + 1) / 30
        p0 = 0.05 * np.array([np.cos(a0) - 1, np.sin(a0), 0.0])
        p1 = 0.05 * np.array([np.cos(a1) - 1, np.sin(a1), 0.0])
        R, c = env.commanded_pose()
        target_R = R0 @ axis_angle([0, 0, 1], 0.01 * (k + 1))
        target_c = c0 + R0 @ p1
        dx, dR = R.T @ (target_c - c), R.T @ target_R
        robot.send_action(Action(dx=dx, dR=dR), period_s=0.1, step=k)
        Ra, ca = env.arm.fk(env.joints())
        worst_arm = max(worst_arm, float(np.linalg.norm(ca - target_c)))
        worst_rot = max(worst_rot, float(np.degrees(rotation_angle(Ra.T @ target_R))))
        obs = robot.get_observation()
        worst_tool = max(worst_tool, float(np.linalg.norm(obs.pose[1] - target_c)))
        q = obs.joints
        assert np.all(q >= JOINT_RANGES[:, 0] - 1e-9) and np.all(q <= JOINT_RANGES[:, 1] + 1e-9)
        assert np.linalg.norm(p1 - p0) > 0.009  # each step really moves
    assert worst_arm < 0.002 and worst_rot < 1.0 and worst_tool < 0.006


def test_refuses_targets_out_of_reach(robot):
    robot.reset_fault()
    robot.begin_episode(seed=11, split="train")
    robot.arm("test")
    env = robot.env
    far = np.array([0.55, 0.38, 1.15])  # the far corner of the workspace box: 1.3 m from the base
    refused = None
    for k in range(40):
        R, c = env.commanded_pose()
        tcp = c + R @ np.asarray(robot.safety.limits.tcp)
        q_before = env.joints()
        try:
            robot.send_action(Action(dx=R.T @ (far - tcp)), period_s=0.1, step=k)
        except RobotError as e:
            refused = (k, str(e))
            assert np.array_equal(env.joints(), q_before)  # the arm did not move
            break
    assert refused is not None and "reach" in refused[1] and refused[0] > 3
    assert any(e.kind == "out_of_reach" for e in robot.safety.events)
    # the arm still answers for a reachable target afterwards
    robot.send_action(Action(dx=np.array([0.0, 0.0, -0.02])), period_s=0.1)


def test_ik_reports_unreachable_poses():
    arm = XArm7()
    R, c = arm.fk(arm.home)
    q, ok, err = arm.solve(R, c + np.array([0.0, 0.05, -0.03]), arm.home)
    assert ok and err < 0.002
    q, ok, err = arm.solve(R, arm.base_pos + np.array([0.0, 2.0, 0.3]), arm.home)
    assert not ok and err > 0.5
    assert np.all(q >= JOINT_RANGES[:, 0]) and np.all(q <= JOINT_RANGES[:, 1])
