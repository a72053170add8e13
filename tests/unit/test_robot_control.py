"""The control loop: an oracle (recorded demonstrations' ground-truth actions, replayed at 10 Hz)
reproduces their success through safety and the drivers; step length, gripper hysteresis,
streaming with late actions dropped, and the episode record."""

import json
import math
import time

import numpy as np
import pytest

from core.action import ACTION_LAYOUT
from core.evaluation import MILESTONE, NEAR_M, failure_mode
from robot.control import EpisodeSpec, GripperHysteresis, run_episode, step_length, to_action
from robot.drivers import make_robot
from robot.drivers.sim import FINGER_CLEARANCE_M
from robot.policies import ConstantPolicy, PolicyMismatch, ReplayPolicy
from robot.recording import read_steps
from sim.record import EpisodeConfig, record_episode
from sim.scene import TARGET_RADIUS

DEMOS = [("push", 11), ("push", 23), ("stack", 12), ("stack", 31)]


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    out = {}
    for task, seed in DEMOS:
        r = record_episode(EpisodeConfig(task=task, seed=seed, width=64, height=48), root / f"{task}_{seed}")
        assert r.success  # the demonstrators succeed; the oracle must too
        out[(task, seed)] = root / f"{task}_{seed}"
    return out


@pytest.fixture(scope="module")
def robots():
    made = {}

    def get(driver, task):
        if (driver, task) not in made:
            made[driver, task] = make_robot(driver, {"task": task, "width": 64, "height": 48})
            made[driver, task].connect()
        return made[driver, task]

    yield get
    for r in made.values():
        r.disconnect()


@pytest.mark.parametrize("task,seed", DEMOS)
def test_the_oracle_reproduces_each_demonstration_at_10_hz(demos, robots, task, seed, tmp_path):
    robot = robots("sim", task)
    robot.arm("test")
    policy = ReplayPolicy.from_episode(demos[task, seed], rate_hz=10)
    result = run_episode(
        robot, policy, EpisodeSpec(seed=seed, split="train", max_steps=len(policy) + 20, rate_hz=10), tmp_path / "ep"
    )
    assert result.outcome == "success", result.summary
    # the paper's partial success, judged by the simulator: a push moved the object, a stack lifted it
    partial, m = MILESTONE[task], result.summary["milestones"]
    assert m[partial] is True and 0 < m[f"{partial}_at_step"] < result.steps, m
    assert m["closest_gap_m"] < NEAR_M  # the tool's centre came to the object
    if task == "push":  # the object ended nearer the target than it started, inside the circle
        assert m["to_target_m"] < TARGET_RADIUS < m["start_to_target_m"]
        # its way along the start–target line and off it: what is left of the line and the offset
        # make up its distance to the target
        left = m["start_to_target_m"] - m["along_line_m"]
        assert math.hypot(left, m["across_line_m"]) == pytest.approx(m["to_target_m"], abs=2e-4)
        assert m["along_line_m"] > m["start_to_target_m"] - TARGET_RADIUS and abs(m["across_line_m"]) < TARGET_RADIUS
    else:  # came down to the small object, carried it above the large object's top and put it down on it
        assert m["closest_low_gap_m"] < NEAR_M
        from bench.closes import CLIMBED_M, closes, end_height, plot, pressing, where

        # the demonstration's one grasp, read back from the steps as where the gripper closed
        found = closes(tmp_path / "ep", split="train", seed=seed)
        assert [where(c) for c in found] == ["at the object"], found
        assert max(abs(found[0]["ahead_m"]), abs(found[0]["aside_m"])) < NEAR_M
        # it ended at the stack's success, the tool's centre low over the large object, not climbed away
        height, ever_closed = end_height(tmp_path / "ep")
        assert ever_closed and 0 < height < CLIMBED_M / 2
        plot({"oracle": found}, tmp_path / "closes.png")
        assert (tmp_path / "closes.png").read_bytes()[:4] == b"\x89PNG"
        assert m["clearance_m"] > 0 and m["to_base_m"] < m["base_radius_m"]
        assert pressing(tmp_path / "ep", split="train", seed=seed) == []  # it never pressed the table
    assert robot.frames == 3 * result.steps  # each 10 Hz step lasted its period: three 30 Hz frames
    steps = read_steps(tmp_path / "ep")
    # never clipped, but for a millimetre or two off a grasp's steps where the replayed fingertips
    # (measured, sagging against the grip) come nearer the table than the floor's clearance
    lifted = [np.linalg.norm(np.subtract(s["action"][:3], s["sent"][:3])) for s in steps if s["clipped"]]
    assert all(s["clipped"] in ([], ["workspace"]) for s in steps)
    assert len(lifted) <= 0.1 * len(steps) and all(h < FINGER_CLEARANCE_M for h in lifted), lifted
    assert np.allclose(steps[0]["sent"][:3], np.array(steps[0]["predicted"][:3]) * policy.scale)


@pytest.mark.parametrize("yaw", [0.0, 1.1, -2.5])
def test_a_close_is_split_along_the_cameras_heading(yaw):
    from bench.closes import heading_split

    # a camera heading along world +y, pitched 60 degrees down (OpenCV: x right, y down, z forward), turned by yaw
    p = np.radians(60)
    x, z = np.array([1.0, 0, 0]), np.array([0, np.cos(p), -np.sin(p)])
    turn = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    R = turn @ np.column_stack([x, np.cross(z, x), z])
    # the object 3 cm ahead of the tool and 1 cm to its right, as seen from the tool
    miss = (turn @ np.array([0.01, 0.03, 0]))[:2]
    assert heading_split(R, miss) == pytest.approx((0.03, 0.01))
    assert heading_split(R, -miss) == pytest.approx((-0.03, -0.01))


def test_the_oracle_succeeds_through_the_simulated_arm(demos, robots, tmp_path):
    robot = robots("sim-xarm7", "stack")
    robot.arm("test")
    policy = ReplayPolicy.from_episode(demos["stack", 12], rate_hz=10)
    result = run_episode(
        robot, policy, EpisodeSpec(seed=12, split="train", max_steps=len(policy) + 20, rate_hz=10), tmp_path / "ep"
    )
    assert result.outcome == "success", result.summary
    assert result.summary["milestones"]["grasped"] is True and result.summary["milestones"]["object_lifted_m"] > 0.02
    joints = [s["pose"] for s in read_steps(tmp_path / "ep")]
    assert len(joints) == result.steps


def test_the_episode_record(demos, robots, tmp_path):
    robot = robots("sim", "push")
    robot.arm("test")
    policy = ReplayPolicy.from_episode(demos["push", 11], rate_hz=10)
    result = run_episode(robot, policy, EpisodeSpec(seed=11, split="train", max_steps=8), tmp_path / "ep")
    assert result.outcome == "max_steps" and result.steps == 8
    folder = tmp_path / "ep"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["outcome"] == "max_steps" and summary["spec"]["rate_hz"] == 10
    assert set(summary["latency"]) == {"capture_s", "inference_s", "safety_s", "command_s"}
    assert summary["step_length_source"] == "policy median metric step"
    # eight steps from the start: the tool has not reached the object yet, and nothing moved it
    m = summary["milestones"]
    assert m["reached"] is False and m["object_moved_m"] < 0.01 and m["reached_at_step"] is None
    assert m["to_target_m"] == m["start_to_target_m"] > TARGET_RADIUS  # nothing moved it
    assert abs(m["along_line_m"]) < 0.01 and abs(m["across_line_m"]) < 0.01
    assert failure_mode("push", False, m, 8) == (
        "never near the object" if m["closest_gap_m"] > NEAR_M else "passed beside the object"
    )
    steps = read_steps(folder)
    assert [s["step"] for s in steps] == list(range(8))
    assert all(s["latency"]["inference_s"] >= 0 and "commanded" in s for s in steps)
    lines = [ln for ln in (folder / "trajectory.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 8 and len(lines[0].split()) == 8
    assert (folder / "video.mp4").stat().st_size > 500 and json.loads((folder / "events.json").read_text()) == []


def test_step_length_is_never_above_the_safety_limit():
    assert step_length(None, {"median_step_m": 0.012}, 0.08) == (0.012, "policy median metric step")
    length, source = step_length(None, {"median_metric_step_m": 0.012, "median_step_norm": 0.5}, 0.08)
    assert length == pytest.approx(0.024) and "median_step_norm" in source
    assert step_length(0.02, {"median_step_m": 0.012}, 0.08) == (0.02, "request")
    length, source = step_length(0.5, {}, 0.08)
    assert length == 0.08 and "capped" in source
    assert step_length(None, {}, 0.08)[1] == "default"
    a = to_action(np.r_[0.0, 0.0, 1.0, 1, 0, 0, 0, 1, 0, 0.9], 0.02, GripperHysteresis())
    assert np.allclose(a.dx, [0, 0, 0.02]) and a.gripper == 1


def test_a_stalling_policy_is_lengthened_to_the_least_step(robots, tmp_path):
    robot = robots("sim", "push")
    creep = [0.0, 0.0, 0.02, 1, 0, 0, 0, 1, 0, 1]  # 2 % of a unit forward every step
    paths = {}
    for least in (None, 0.5):
        robot.arm("test")
        spec = EpisodeSpec(seed=3, split="train", max_steps=6, min_step_norm=least, record_video=False)
        run_episode(robot, ConstantPolicy(creep, task="push", step_m=0.01), spec, tmp_path / f"ep-{least}")
        steps = read_steps(tmp_path / f"ep-{least}")
        paths[least] = np.array([np.linalg.norm(s["sent"][:3]) for s in steps])
    assert np.allclose(paths[None], 0.0002, atol=1e-6)  # as predicted: 0.02 × 1 cm
    assert np.allclose(paths[0.5][1:], 0.005, atol=1e-6)  # lengthened to 0.5 × 1 cm (after the accel cap)
    with pytest.raises(ValueError, match="min_step_norm"):
        EpisodeSpec(min_step_norm=2.0)


def test_a_tool_driven_into_the_table_is_read_back_as_pressing_it(robots, tmp_path):
    from bench.closes import grasped, pressing, small_object, start_bearing
    from sim.scene import TABLE_TOP
    from sim.takeover import PRESSING_M, presses_table
    from sim.tool import TCP

    robot = robots("sim", "stack")
    robot.arm("test")
    # along the camera's optical axis, forward and down, 1 cm a step: the table within about 3 s
    dive = [0.0, 0.0, 1.0, 1, 0, 0, 0, 1, 0, 0]
    spec = EpisodeSpec(seed=12, split="train", max_steps=60, record_video=False)
    result = run_episode(robot, ConstantPolicy(dive, task="stack", step_m=0.01), spec, tmp_path / "ep")
    pressed = pressing(tmp_path / "ep", split="train", seed=12)
    steps = read_steps(tmp_path / "ep")
    first = next(i for i, s in enumerate(steps) if "workspace" in (s["clipped"] or []))
    assert [i for i, s in enumerate(steps) if presses_table(s)][0] >= first
    # held up by the floor, the tool keeps the orientation it was commanded and its fingers stay out
    # of the table (at no clearance the fingertips dragged on it and the tool pivoted 30° about them)
    from robot.safety import GRABBER_FINGER_CORNERS

    assert _most_off_command_deg(steps) < 2.0
    for s in steps:
        R, c = np.array(s["pose"]["R"]), np.array(s["pose"]["c"])
        lowest = min((c + R @ np.array(p))[2] for p in GRABBER_FINGER_CORNERS)
        assert lowest > TABLE_TOP - 0.001, (s["step"], lowest - TABLE_TOP)
    assert 10 <= len(pressed) <= result.summary["clipped_steps"] and len(pressed) <= len(steps) - first
    # read where the tool was: its gap to the small object's side across the table, at the last step
    R, c = np.array(steps[-1]["pose"]["R"]), np.array(steps[-1]["pose"]["c"])
    tcp, top = c + R @ TCP, small_object(tmp_path / "ep", "train", 12)
    assert tcp[2] - TABLE_TOP < PRESSING_M
    assert pressed[-1] == pytest.approx(np.linalg.norm(tcp[:2] - np.array(top.xy)) - top.footprint_radius)
    # the object's bearing at the start: to the right where its centre shows right of the image's middle
    R0, c0 = np.array(steps[0]["pose"]["R"]), np.array(steps[0]["pose"]["c"])
    seen = R0.T @ (np.array([*top.xy, TABLE_TOP + top.half_height]) - c0)  # camera frame: x right, z ahead
    bearing = start_bearing(tmp_path / "ep", "train", 12)
    assert seen[2] > 0 and np.sign(bearing) == np.sign(seen[0]) and abs(bearing) < 60
    assert not grasped(tmp_path / "ep")


def _most_off_command_deg(steps) -> float:
    """The largest angle between the tool's observed orientation and the one commanded a step before."""
    from core.geometry import rotation_angle

    return max(
        np.degrees(rotation_angle(np.array(steps[s["step"] - 1]["commanded"]["R"]).T @ np.array(s["pose"]["R"])))
        for s in steps[1:]
    )


def test_at_the_old_floor_a_tool_driven_into_the_table_pivots_off_its_command(tmp_path):
    """The study's ``--floor fingers-0mm`` (sessions 10–27: the fingertips allowed down to the table
    top itself) reproduces what the 2 mm floor ends: the same dive pivots the tool far off its command."""
    from bench.study import FLOORS

    robot = make_robot("sim", {"task": "stack", "width": 64, "height": 48, "safety": FLOORS["fingers-0mm"]()})
    with robot:
        robot.arm("test")
        dive = [0.0, 0.0, 1.0, 1, 0, 0, 0, 1, 0, 0]
        spec = EpisodeSpec(seed=12, split="train", max_steps=60, record_video=False)
        run_episode(robot, ConstantPolicy(dive, task="stack", step_m=0.01), spec, tmp_path / "ep")
    assert _most_off_command_deg(read_steps(tmp_path / "ep")) > 10.0


def test_gripper_hysteresis():
    g = GripperHysteresis(close=0.6, open_=0.4)
    assert [g(p) for p in (0.5, 0.61, 0.5, 0.45, 0.39, 0.55, 0.6)] == [0, 1, 1, 1, 0, 0, 1]


def test_a_policy_that_does_not_fit_is_refused(robots, tmp_path):
    robot = robots("sim", "push")
    robot.arm("test")
    with pytest.raises(PolicyMismatch, match="task"):
        run_episode(robot, ConstantPolicy(np.zeros(10), task="stack"), EpisodeSpec(seed=1), tmp_path / "a")
    wrong = ConstantPolicy(np.zeros(10), task="push", action_layout=list(reversed(ACTION_LAYOUT)))
    with pytest.raises(PolicyMismatch, match="layout"):
        run_episode(robot, wrong, EpisodeSpec(seed=1), tmp_path / "b")


class Sluggish:
    """Inference that takes longer than the period every other step."""

    def __init__(self, delay_s):
        self.n, self.delay_s = 0, delay_s
        self.config = {"task": "push", "action_layout": list(ACTION_LAYOUT), "median_step_m": 0.005}

    def predict(self, image):
        self.n += 1
        if self.n % 2 == 0:
            time.sleep(self.delay_s)
        return np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 0]


def test_streaming_drops_late_actions_and_keeps_the_rate(robots, tmp_path):
    robot = robots("sim", "push")
    robot.arm("test")
    rate = 10.0
    result = run_episode(
        robot,
        Sluggish(0.13),
        EpisodeSpec(seed=11, split="train", max_steps=8, mode="streaming", rate_hz=rate),
        tmp_path / "ep",
    )
    steps = read_steps(tmp_path / "ep")
    dropped = [s["step"] for s in steps if s.get("dropped")]
    assert set(dropped) >= {1, 3, 5, 7}  # (a loaded machine may make a quick step late too)
    assert result.summary["dropped"] == len(dropped) and result.summary["sent"] == 8 - len(dropped)
    assert robot.frames == 8 * 3  # a dropped step holds for its period: world time keeps the clock
    stamps = np.array([s["t"] for s in steps])
    # the clock, not the work, sets the pace: each step waits for its tick (work alone would start
    # the next step at once, a render's time later), and no tick is crammed in after a late step.
    # The stamps are capture times, so a render slowed by the machine's load moves one by tens of ms
    assert np.all(np.diff(stamps) > 0.5 / rate)
    assert stamps[-1] - stamps[0] > (len(stamps) - 1.5) / rate


class Broken:
    def __init__(self):
        self.n = 0
        self.config = {"task": "push", "action_layout": list(ACTION_LAYOUT), "median_step_m": 0.01}

    def predict(self, image):
        self.n += 1
        if self.n == 3:
            raise RuntimeError("inference server crashed")
        return np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 0]


def test_a_policy_that_raises_ends_the_episode_recorded_and_stopped(robots, tmp_path):
    robot = robots("sim", "push")
    robot.reset_fault()
    robot.arm("test")
    result = run_episode(robot, Broken(), EpisodeSpec(seed=11, split="train", max_steps=10), tmp_path / "ep")
    assert result.outcome == "error" and "crashed" in result.summary["error"]
    assert result.steps == 2 and len(read_steps(tmp_path / "ep")) == 2
    assert robot.safety.state == "stopped:fault"
    robot.reset_fault()
