"""The demonstrator taking over mid-episode (sim.takeover): from where a controller left the tool,
it finishes the task, and its correction is filmed as a demonstration that starts there."""

import json

import numpy as np
import pytest

from core.trajectory import read_tum
from robot.control import EpisodeSpec, run_episode
from robot.drivers.sim import SimConfig, SimRobot
from robot.policies import ConstantPolicy
from sim.demonstrators import MIN_TCP_HEIGHT
from sim.env import GrabberEnv
from sim.record import EpisodeConfig
from sim.scene import TABLE_TOP
from sim.takeover import record_takeover, tool_pose_of
from sim.tool import TCP, camera_centre_for_tcp, tool_orientation
from tests.helpers import tcp_path
from workers.datasets.episodes import from_sim_episode

SIZE = (96, 72)
SEED = 11


def test_tool_pose_of_inverts_the_hands_pose():
    rng = np.random.default_rng(0)
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3, 3), rng.uniform(0.2, 1.3), rng.uniform(-0.4, 0.4)
        tcp = rng.uniform(-0.3, 0.3, 3)
        R = tool_orientation(yaw, pitch, roll)
        p = tool_pose_of(R, camera_centre_for_tcp(R, tcp))
        np.testing.assert_allclose(tool_orientation(p.yaw, p.pitch, p.roll), R, atol=1e-9)
        np.testing.assert_allclose(p.tcp, tcp, atol=1e-9)


def test_the_demonstrator_finishes_a_push_the_robot_took_off_course(tmp_path):
    # the sim robot, through its safety layer, drives the tool sideways and down for eight steps
    stray = np.array([0.6, 0.0, 0.5, 1, 0, 0, 0, 1, 0, 1.0])
    robot = SimRobot(SimConfig(task="push", width=SIZE[0], height=SIZE[1]))
    with robot:
        robot.arm("test")
        spec = EpisodeSpec(task="push", seed=SEED, split="train", max_steps=8, record_video=False)
        result = run_episode(robot, ConstantPolicy(stray, task="push", step_m=0.01), spec, tmp_path / "robot")
        assert result.steps == 8 and not result.success
        R, c = robot.on_sim_thread(lambda: robot.env.world.tool_pose())
        cfg = EpisodeConfig(task="push", seed=SEED, split="train", width=SIZE[0], height=SIZE[1])
        out = tmp_path / "takeover"
        rec = robot.on_sim_thread(lambda: record_takeover(robot.env.world, cfg, out, after_steps=8, by="constant"))
    meta = json.loads((out / "meta.json").read_text())
    assert rec.success and meta["success"]
    assert {k: meta["takeover"][k] for k in ("after_steps", "by")} == {"after_steps": 8, "by": "constant"}
    assert meta["takeover"]["at_start"]["tcp"] == pytest.approx(list(c + R @ TCP), abs=0.002)
    tr = read_tum(out / "groundtruth.txt")
    assert len(tr.c) == rec.frames == len(meta["frames"])
    # the demonstration starts where the robot left the tool, not where the seed's demonstrator began
    np.testing.assert_allclose(tr.c[0], c, atol=1e-6)
    np.testing.assert_allclose(tr.R[0], R, atol=1e-6)
    assert np.linalg.norm(tr.c[0] - GrabberEnv.default_start(SEED)[1]) > 0.03
    # in a snapshot it stands beside the seed's own demonstration, under its own id
    ep = from_sim_episode(out)
    assert ep.id == "takeover-takeover-constant" and ep.labels["takeover"]["after_steps"] == 8
    # another round's correction in the same scene, from another policy, gets another id
    meta["takeover"]["by"] = "constant-round2"
    (out / "meta.json").write_text(json.dumps(meta))
    assert from_sim_episode(out).id == "takeover-takeover-constant-round2"


def _pose_at(tcp, yaw, pitch):
    R = tool_orientation(yaw, pitch)
    return R, camera_centre_for_tcp(R, tcp)


def test_a_push_in_line_is_carried_on_not_lifted_and_begun_again(tmp_path):
    env = GrabberEnv("push", width=SIZE[0], height=SIZE[1])
    env.reset(seed=SEED, split="train")
    w = env.world
    o, target = w.object_position(0)[:2], np.array(w.spec.target)
    d = (target - o) / np.linalg.norm(target - o)
    z = TABLE_TOP + MIN_TCP_HEIGHT + 0.003
    tcp = np.array([*(o - d * (w.spec.objects[0].footprint_radius + 0.03)), z])
    env.reset(seed=SEED, split="train", start=_pose_at(tcp, float(np.arctan2(d[1], d[0])), np.radians(50)))
    env.move_to(*env.commanded_pose(), gripper=1, duration_s=0.5)  # the jaws shut, as a push has them
    cfg = EpisodeConfig(task="push", seed=SEED, split="train", width=SIZE[0], height=SIZE[1])
    rec = record_takeover(env.world, cfg, tmp_path / "t", after_steps=1)
    env.close()
    path = tcp_path(tmp_path / "t")
    assert rec.success
    # the first two seconds: pushing along the table, not up to the approach height 9 cm above it
    assert path[:60, 2].max() < z + 0.01
    assert np.linalg.norm(path[60, :2] - path[0, :2]) > 0.02


def test_a_grasp_beside_the_object_closes_in_from_there(tmp_path):
    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    env.reset(seed=SEED, split="train")
    w = env.world
    top = w.spec.objects[1]
    o = w.object_position(1)
    grasp_z = TABLE_TOP + max(top.half_height, MIN_TCP_HEIGHT)
    yaw = np.pi / 2
    tcp = np.array([o[0], o[1] - 0.015, grasp_z + 0.01])  # a little short of it, towards the demonstrator
    env.reset(seed=SEED, split="train", start=_pose_at(tcp, yaw, np.radians(60)))
    env.hold(0.3)
    assert np.linalg.norm(w.object_position(1)[:2] - o[:2]) < 0.005  # the fingers did not knock it over
    cfg = EpisodeConfig(task="stack", seed=SEED, split="train", width=SIZE[0], height=SIZE[1])
    rec = record_takeover(env.world, cfg, tmp_path / "t", after_steps=1)
    env.close()
    meta = json.loads((tmp_path / "t" / "meta.json").read_text())
    closed = next(f["index"] for f in meta["frames"] if f["gripper"])
    path = tcp_path(tmp_path / "t")
    assert rec.success
    # up to the grasp the tool stayed low: it did not go back 10 cm above the object first
    assert path[: closed + 1, 2].max() < grasp_z + 0.03


def test_the_world_must_match_the_config(tmp_path):
    env = GrabberEnv("push", width=SIZE[0], height=SIZE[1])
    env.reset(seed=SEED, split="train")
    try:
        with pytest.raises(ValueError, match="96×72"):
            record_takeover(env.world, EpisodeConfig(task="push", seed=SEED), tmp_path / "t", after_steps=1)
        with pytest.raises(ValueError, match="not a stack scene"):
            cfg = EpisodeConfig(task="stack", seed=SEED, width=SIZE[0], height=SIZE[1])
            record_takeover(env.world, cfg, tmp_path / "u", after_steps=1)
    finally:
        env.close()


def _stopped_after(robot, tmp_path, name, max_steps, bump_at=None, task="push", when="reached", still=False):
    """Steps a policy that drives away from the scene (``still``: holds where it is) runs under the
    study's takeover trigger ``when``; ``bump_at``: after that step push's object is shifted 3 cm
    across the table, as if the tool had hit it, or on stack the tool is taken to the small object's
    side at grasping height."""
    import threading

    import mujoco

    from bench.study import takeover_after_milestone

    stop = threading.Event()
    trigger = takeover_after_milestone(robot, task, SEED, max_steps, stop, when)

    def bump():
        w = robot.env.world
        if task == "push":
            adr = w.model.joint("obj0_free").qposadr[0]
            w.data.qpos[adr] += 0.03
            mujoco.mj_forward(w.model, w.data)
            return
        o, top = w.object_position(1), w.spec.objects[1]
        tcp = np.array([o[0], o[1] - top.footprint_radius - 0.01, TABLE_TOP + max(top.half_height, MIN_TCP_HEIGHT)])
        robot.env.move_to(*_pose_at(tcp, np.pi / 2, np.radians(60)), 0, 1.0)

    def on_step(record):
        if record["step"] == bump_at:
            robot.on_sim_thread(bump)
        trigger(record)

    robot.reset_fault("test")
    robot.arm("test")
    away = np.array([0.0, 0.0, 0.0 if still else -0.5, 1, 0, 0, 0, 1, 0, 0.0])  # backwards, away from the scene
    spec = EpisodeSpec(task=task, seed=SEED, split="train", max_steps=max_steps, record_video=False)
    policy = ConstantPolicy(away, task=task, step_m=0.005)
    result = run_episode(robot, policy, spec, tmp_path / name, stop=stop, on_step=on_step)
    return result


def test_the_study_takes_over_a_few_steps_after_the_policy_reached_the_object(tmp_path):
    from bench.study import TAKEOVER_DELAY, TAKEOVER_LAST

    robot = SimRobot(SimConfig(task="push", width=SIZE[0], height=SIZE[1]))
    with robot:
        never = _stopped_after(robot, tmp_path, "never", 50)
        bumped = _stopped_after(robot, tmp_path, "bumped", 50, bump_at=4)
    # not reached: the demonstrator takes over at the closed loop's last share
    assert never.outcome == "operator_stop" and never.steps == int(TAKEOVER_LAST * 50)
    # reached (the object moved) after step 4: at most TAKEOVER_DELAY steps later
    assert bumped.outcome == "operator_stop" and 5 <= bumped.steps <= 5 + TAKEOVER_DELAY < never.steps


def test_the_study_takes_over_a_few_steps_after_the_tool_lifted_off_the_object_it_reached(tmp_path):
    """The trigger "lifted": the tool, having reached the object, rises ``LIFT_OFF_M`` — not when
    it reached it and stays at its height, and never on stack."""
    import threading

    from bench.study import LIFT_DELAY, LIFT_OFF_M, TAKEOVER_LAST, takeover_after_milestone
    from robot.recording import read_steps

    robot = SimRobot(SimConfig(task="push", width=SIZE[0], height=SIZE[1]))
    with robot:
        never = _stopped_after(robot, tmp_path, "never", 50, when="lifted")
        rising = _stopped_after(robot, tmp_path, "rising", 50, bump_at=4, when="lifted")
        held = _stopped_after(robot, tmp_path, "held", 50, bump_at=4, when="lifted", still=True)  # reached, stays down
    assert never.steps == held.steps == int(TAKEOVER_LAST * 50)
    # backwards from the camera is up: stopped within LIFT_DELAY steps of the step whose record
    # shows the tool's centre point LIFT_OFF_M above where it was when the object had moved
    z = [(np.asarray(r["pose"]["c"]) + np.asarray(r["pose"]["R"]) @ TCP)[2] for r in read_steps(tmp_path / "rising")]
    lift = next(i for i in range(5, len(z)) if z[i] >= min(z[4 : i + 1]) + LIFT_OFF_M)
    assert rising.outcome == "operator_stop" and lift + 1 <= rising.steps <= lift + 1 + LIFT_DELAY < never.steps
    with pytest.raises(ValueError, match="push's"):
        takeover_after_milestone(None, "stack", SEED, 50, threading.Event(), "lifted")


def test_the_study_takes_over_a_few_steps_after_the_tool_came_to_the_small_object(tmp_path):
    from bench.study import TAKEOVER_DELAY, TAKEOVER_LAST

    robot = SimRobot(SimConfig(task="stack", width=SIZE[0], height=SIZE[1]))
    with robot:
        never = _stopped_after(robot, tmp_path, "never", 50, task="stack", when="near")
        came = _stopped_after(robot, tmp_path, "came", 50, bump_at=4, task="stack", when="near")
        # at the object, but the milestone (grasped) never met: "reached" waits to the end
        grasp_only = _stopped_after(robot, tmp_path, "grasp", 50, bump_at=4, task="stack", when="reached")
    assert never.steps == grasp_only.steps == int(TAKEOVER_LAST * 50)
    assert came.outcome == "operator_stop" and 5 <= came.steps <= 5 + TAKEOVER_DELAY < never.steps


def test_the_study_takes_over_from_a_tool_pressing_the_table_and_slides_in_along_it(tmp_path):
    """The trigger "pressing": a few steps after a policy first drives the tool into the table (the
    safety layer's floor holding it up), never for one that stays clear of it; the correction from
    there, its grasp approached "low" as the demonstrations it joins, slides in at the table's height
    up to the close, where one approached from above climbs first."""
    import threading
    from functools import partial

    from bench.study import TAKEOVER_DELAY, TAKEOVER_LAST, takeover_after_milestone
    from robot.recording import read_steps
    from sim.takeover import presses_table

    robot = SimRobot(SimConfig(task="stack", width=SIZE[0], height=SIZE[1]))
    with robot:
        never = _stopped_after(robot, tmp_path, "never", 50, task="stack", when="pressing")
        paths, dives = {}, []
        for approach in ("low", "above"):  # the closed loop is deterministic: the same dive each time
            robot.reset_fault("test")
            robot.arm("test")
            stop = threading.Event()
            trigger = takeover_after_milestone(robot, "stack", SEED, 100, stop, "pressing")
            dive = np.array([0.0, 0.0, 1.0, 1, 0, 0, 0, 1, 0, 0.0])  # along the line of sight, into the table
            spec = EpisodeSpec(task="stack", seed=SEED, split="train", max_steps=100, record_video=False)
            policy = ConstantPolicy(dive, task="stack", step_m=0.01)
            dived = run_episode(robot, policy, spec, tmp_path / f"dive-{approach}", stop=stop, on_step=trigger)
            first = next(s["step"] for s in read_steps(tmp_path / f"dive-{approach}") if presses_table(s))
            dives.append((first, dived.outcome, dived.steps))
            cfg = EpisodeConfig(
                task="stack", seed=SEED, split="train", width=SIZE[0], height=SIZE[1], approach=approach
            )
            out = tmp_path / approach
            take = partial(record_takeover, robot.env.world, cfg, out, after_steps=dived.steps)
            rec = robot.on_sim_thread(take)
            meta = json.loads((out / "meta.json").read_text())
            closed = next(f["index"] for f in meta["frames"] if f["gripper"])
            paths[approach] = (rec.success, tcp_path(out)[: closed + 1])
    assert never.outcome == "operator_stop" and never.steps == int(TAKEOVER_LAST * 50)
    assert dives[0] == dives[1]
    first, outcome, steps = dives[0]
    assert outcome == "operator_stop" and first + 1 <= steps <= first + 1 + TAKEOVER_DELAY < 100
    (low_ok, low), (_, above) = paths["low"], paths["above"]
    assert low_ok and low[0, 2] - TABLE_TOP < 0.06
    # low: never more than a few centimetres above where it started, down at the table; above: 10 cm over the object
    assert low[:, 2].max() < low[0, 2] + 0.03 and above[:, 2].max() > low[:, 2].max() + 0.05


def test_the_tool_is_at_the_object_beside_it_at_grasping_height_not_above_or_away():
    from core.evaluation import DOWN_M
    from sim.takeover import NEAR_M, tool_at_object

    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    try:
        env.reset(seed=SEED, split="train")
        w = env.world
        o, top = w.object_position(1), w.spec.objects[1]
        grasp_z = TABLE_TOP + max(top.half_height, MIN_TCP_HEIGHT)
        side = o[1] - top.footprint_radius
        top_z = o[2] + w.object_half_height(1)
        cases = {
            (side - NEAR_M / 2, grasp_z): True,  # just short of it, at grasping height
            (side - NEAR_M * 2, grasp_z): False,  # 4 cm short
            (side - NEAR_M / 2, top_z + DOWN_M + 0.03): False,  # over it, too high
        }
        for (y, z), at in cases.items():
            env.reset(seed=SEED, split="train", start=_pose_at(np.array([o[0], y, z]), np.pi / 2, np.radians(60)))
            assert tool_at_object(env.world, "stack") is at, (y, z)
    finally:
        env.close()


def test_a_second_dagger_round_aggregates_the_first_rounds_corrections():
    from bench.study import arms, takeover_folder_name, takeover_rounds

    second = "spatial-dagger-reached2-100-home"
    first = arms("push")[second]["takeover_of"]
    rounds = takeover_rounds("push", second)
    # every round's policy, the first first, ending with the policy the second round took over from
    assert [r[0] for r in rounds] == [arms("push")[first]["takeover_of"], first]
    assert takeover_rounds("push", first) == rounds[:1] and takeover_rounds("push", rounds[0][0]) == []
    # each round's corrections have their own folder
    assert len({takeover_folder_name(*r) for r in rounds}) == 2


def test_corrections_from_fewer_scenes_share_the_folder_and_get_their_own_snapshot():
    from bench.study import arms, takeover_rounds, takeover_snapshot_tag, training_recipe

    whole, half = "spatial-grip3-dagger-100-home", "spatial-grip3-dagger150-100-home"
    # the same policy drove both, so the corrections' folder is one
    assert takeover_rounds("stack", half) == takeover_rounds("stack", whole)
    # but the snapshots differ: 150 of 300 scenes is other data than all 300
    assert takeover_snapshot_tag("stack", half, 300) != takeover_snapshot_tag("stack", whole, 300)
    assert takeover_snapshot_tag("stack", half, 150) == takeover_snapshot_tag("stack", whole, 150)
    # the count is the study's, not the training's
    assert "takeover_scenes" in arms("stack")[half] and "takeover_scenes" not in training_recipe(arms("stack")[half])


def test_a_failed_corrections_cause_is_read_from_the_scene(tmp_path):
    import mujoco

    from bench.study import correction_causes, corrections_by_state
    from sim.takeover import scene_state, takeover_state, why_correction_failed

    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    env.reset(seed=SEED, split="train")
    w = env.world
    upright = scene_state(w)
    # the policy knocks the small object over: a quarter turn about the table's x axis
    adr = w.model.joint("obj1_free").qposadr[0]
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]), w.data.qpos[adr + 3 : adr + 7])
    w.data.qpos[adr + 3 : adr + 7] = turned
    w.data.qpos[adr + 2] += 0.02
    mujoco.mj_forward(w.model, w.data)
    env.hold(0.5)
    knocked = scene_state(w)
    env.close()
    small = [s["objects"][1] for s in (upright, knocked)]
    assert small[0]["tilt_deg"] < 5 and abs(small[0]["above_table_m"]) < 0.005
    assert small[1]["tilt_deg"] > 60 and not upright["gripper_closed"]
    assert knocked["objects"][0] == upright["objects"][0]  # the large object stood still
    assert why_correction_failed("stack", knocked, knocked) == "the object knocked over before the takeover"
    assert why_correction_failed("stack", upright, knocked) == "the object knocked over during the correction"
    assert why_correction_failed("stack", upright, upright, timed_out=True) == "out of time"
    assert why_correction_failed("stack", upright, upright) == "upright, not finished"
    # the study's count, over a takeover folder
    for i, why in enumerate(
        [{"why": "the policy succeeded"}, {"why": "the correction failed"}]
        + [{"why": "the correction failed", "cause": "out of time"}] * 2
    ):
        (tmp_path / f"stack_{i}").mkdir()
        (tmp_path / f"stack_{i}" / "skipped.json").write_text(json.dumps(why))
    assert correction_causes(tmp_path) == {"out of time": 2, "not recorded": 1}
    # what the demonstrator found, against how its corrections went
    assert takeover_state("stack", upright) == "upright on the table"
    assert takeover_state("stack", knocked) == "knocked over"
    for i, state in enumerate([upright, knocked, knocked, upright]):
        (tmp_path / f"stack_{i}" / "meta.json").write_text(json.dumps({"takeover": {"at_start": state}}))
    (tmp_path / "stack_0" / "skipped.json").unlink()  # 0 recorded; 1, 2 and 3 failed
    assert corrections_by_state(tmp_path, "stack") == {"knocked over": (0, 2), "upright on the table": (1, 1)}


def _corner_seed(env) -> int:
    """A scene whose large object is a box with corners far enough out that the small object
    resting near one is on it but not stacked (the check wants it within 95 % of the longer side)."""

    def far(base) -> bool:
        return base.shape == "box" and 0.85 * np.hypot(*base.size[:2]) > 0.95 * max(base.size[:2]) + 0.003

    return next(s for s in range(600_000, 600_300) if far(_stack_spec(env, s)[0]))


@pytest.mark.parametrize("closed", [False, True])
def test_a_small_object_left_on_the_large_one_is_grasped_where_it_rests(closed, tmp_path):
    """The policy set the small object down near a corner of the large one and let go (and, the
    second time, closed the gripper on nothing above it): the demonstrator grasps it up there, at
    its height above the large object, and stacks it. It used to close at table height, into the
    large object, and with the gripper closed it took the object for held and carried nothing."""
    import mujoco

    from sim.demonstrators import stack_success

    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    seed = _corner_seed(env)
    env.reset(seed=seed, split="train")
    w = env.world
    base, top = w.spec.objects
    b = w.object_position(0)
    corner = w.object_rotation(0)[:2, :2] @ (0.85 * np.array(base.size[:2]))
    adr = w.model.joint("obj1_free").qposadr[0]
    w.data.qpos[adr : adr + 3] = [*(b[:2] + corner), TABLE_TOP + 2 * base.half_height + top.half_height + 0.003]
    mujoco.mj_forward(w.model, w.data)
    env.hold(0.5)
    if closed:
        R = tool_orientation(np.pi / 2, np.radians(60))
        env.move_to(R, camera_centre_for_tcp(R, w.object_position(1) + [0, 0, 0.1]), 1, 0.6)
        env.hold(0.3)
        assert w.gripper_closed and not w.object_in_fingers(1)
    top_of_base = b[2] + w.object_half_height(0)
    assert w.object_position(1)[2] - w.object_half_height(1) == pytest.approx(top_of_base, abs=0.003)
    assert not stack_success(w)  # up there, but not stacked
    cfg = EpisodeConfig(task="stack", seed=seed, split="train", width=SIZE[0], height=SIZE[1])
    rec = record_takeover(w, cfg, tmp_path / "t", after_steps=100)
    env.close()
    path = tcp_path(tmp_path / "t")
    assert rec.success
    assert path[:, 2].min() > top_of_base  # never down into the large object


def test_a_small_box_stacked_lying_on_a_side_is_stacked_and_knocked_over_one_is_corrected(tmp_path):
    """Heights as the objects stand now: a box set on the large object on another face is stacked
    (the check used its upright height and said no), and the demonstrator carries and places a
    knocked-over box at the height it has lying down."""
    import mujoco

    from sim.demonstrators import stack_success

    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    # a brick whose length beats its height by more than the check's 12 mm: upright height would say no
    seed = next(s for s in range(600_000, 600_300) if _long(_stack_spec(env, s)[1]))
    env.reset(seed=seed, split="train")
    w = env.world
    base, top = w.spec.objects
    adr = w.model.joint("obj1_free").qposadr[0]
    on_side = np.zeros(4)
    mujoco.mju_mulQuat(on_side, np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]), w.data.qpos[adr + 3 : adr + 7])
    b = w.object_position(0)
    lying_half = top.size[1]  # a quarter turn about x: its y extent is its height now
    w.data.qpos[adr : adr + 7] = [b[0], b[1], TABLE_TOP + 2 * base.half_height + lying_half + 0.002, *on_side]
    mujoco.mj_forward(w.model, w.data)
    env.hold(0.6)
    assert w.object_half_height(1) == pytest.approx(lying_half, abs=1e-3)
    assert stack_success(w)
    # knocked over beside the large object instead: the demonstrator stacks it as it lies
    w.data.qpos[adr : adr + 3] = [b[0] - 0.1, b[1] - 0.05, TABLE_TOP + lying_half + 0.002]
    mujoco.mj_forward(w.model, w.data)
    env.hold(0.6)
    assert not stack_success(w) and w.object_half_height(1) > top.half_height + 0.005
    cfg = EpisodeConfig(task="stack", seed=seed, split="train", width=SIZE[0], height=SIZE[1])
    rec = record_takeover(w, cfg, tmp_path / "t", after_steps=50)
    env.close()
    assert rec.success


def _long(spec) -> bool:
    return spec.kind == "brick" and spec.size[1] - spec.size[2] > 0.013


def _stack_spec(env, seed):
    env.reset(seed=seed, split="train")
    return env.world.spec.objects


def test_the_milestones_tell_a_tool_over_the_object_from_one_down_at_it():
    from core.evaluation import DOWN_M, failure_mode
    from sim.demonstrators import Milestones

    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    try:
        env.reset(seed=SEED, split="train")
        o, top = env.world.object_position(1), env.world.spec.objects[1]
        top_z = o[2] + env.world.object_half_height(1)
        grasp_z = TABLE_TOP + max(top.half_height, MIN_TCP_HEIGHT)
        found = {}
        for name, z in (("over", top_z + DOWN_M + 0.05), ("down", grasp_z)):
            side = np.array([o[0], o[1] - top.footprint_radius - 0.01, z])
            env.reset(seed=SEED, split="train", start=_pose_at(side, np.pi / 2, np.radians(60)))
            tracker = Milestones("stack")
            for _ in range(3):  # the first reading is the episode's start
                env.hold(0.1)
                found[name] = tracker.update(env.world)
    finally:
        env.close()
    over, down = found["over"], found["down"]
    # both came within a centimetre of its side across the table; only one came down to it
    assert over["closest_gap_m"] < 0.015 and down["closest_gap_m"] < 0.015
    assert over["closest_low_gap_m"] is None and down["closest_low_gap_m"] < 0.015
    assert failure_mode("stack", False, over, 250) == "over the object, never down to it"
    assert failure_mode("stack", False, down, 250) == "fingers did not hold it"


@pytest.mark.parametrize("then", ["push on", "over it", "beside it"])
def test_the_milestones_tell_where_a_reached_object_left_the_jaws(then):
    """Push, once the tool has reached the object: pushed on, it stays in front of the jaws; a tool
    that rises over it and carries on leaves it under the fingers; one that comes down clear of its
    side and carries on leaves it beside the jaws."""
    from sim.demonstrators import Milestones

    env = GrabberEnv("push", width=SIZE[0], height=SIZE[1])
    try:
        env.reset(seed=SEED, split="train")
        w = env.world
        o, target = w.object_position(0)[:2], np.array(w.spec.target)
        d = (target - o) / np.linalg.norm(target - o)
        yaw, pitch = float(np.arctan2(d[1], d[0])), np.radians(50)
        z = TABLE_TOP + MIN_TCP_HEIGHT + 0.003
        tcp = np.array([*(o - d * (w.spec.objects[0].footprint_radius + 0.03)), z])
        env.reset(seed=SEED, split="train", start=_pose_at(tcp, yaw, pitch))
        env.move_to(*env.commanded_pose(), gripper=1, duration_s=0.5)
        tracker = Milestones("push")
        result = tracker.update(env.world)

        def go(delta, steps):
            nonlocal tcp, result
            for _ in range(steps):
                tcp = tcp + np.asarray(delta) / steps
                env.move_to(*_pose_at(tcp, yaw, pitch), gripper=1, duration_s=0.1)
                result = tracker.update(env.world)

        go([*(d * 0.05), 0.0], 5)  # pushed 5 cm on: reached
        assert result["reached"] and result["left_jaws"] is None
        top = env.world.object_position(0)[2] + env.world.object_half_height(0) - TABLE_TOP
        if then == "push on":
            go([*(d * 0.04), 0.0], 4)
        else:
            go([0.0, 0.0, top + 0.05 - z], 4)  # up, the fingertips well clear of its top
            if then == "beside it":
                go([*(np.array([-d[1], d[0]]) * (w.spec.objects[0].footprint_radius + 0.025)), 0.0], 4)
                go([0.0, 0.0, z - tcp[2]], 4)
            go([*(d * 0.12), 0.0], 12)
    finally:
        env.close()
    expected = {"push on": None, "over it": "under", "beside it": "beside"}[then]
    assert result["left_jaws"] == expected
    if expected:
        assert result["left_jaws_at_step"] > 5
