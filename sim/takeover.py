"""The demonstrator takes over from a controller mid-episode, and its correction is filmed.

Behaviour cloning learns only from the states demonstrations visit; a policy that strays meets
states no demonstration showed. DAgger (Ross et al. 2011) labels the states the learner itself
visits with what the expert would do there; here the expert takes over at one of them, as a
person watching the robot would (HG-DAgger, Kelly et al. 2019): the scripted demonstrator of
:mod:`sim.demonstrators` carries on from wherever the tool is — it looks at the world before each
move, so it re-aims a push and grasps again from any state — and what it does from there is
recorded like any demonstration (``sim.record``: video, ground truth, meta with ``takeover``).

The person is the one who recorded that seed's demonstration (the same pace, tremor and style),
with no deliberate first miss.

Example::

    world = ...  # a world some controller has been driving (e.g. robot.drivers.sim's)
    record_takeover(world, EpisodeConfig(task="push", seed=600_012), "takeovers/push_600012", after_steps=40)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.demonstrators import SCRIPTS, Plan, start_pose, tool_beside
from sim.hand import Hand, ToolPose
from sim.record import EpisodeConfig, EpisodeResult, capture, random_streams
from sim.tasks import MOVED_OBJECT
from sim.tool import TCP, tool_orientation
from sim.world import World


def tool_pose_of(R_wc: np.ndarray, c: np.ndarray) -> ToolPose:
    """The hand's pose (TCP, yaw, pitch, roll) for a camera pose: the inverse of
    ``tool_orientation`` and ``camera_centre_for_tcp``.

    >>> p = tool_pose_of(tool_orientation(1.2, 0.7, 0.1), np.zeros(3)); [round(v, 6) for v in (p.yaw, p.pitch, p.roll)]
    [1.2, 0.7, 0.1]
    """
    R = np.asarray(R_wc, dtype=float)
    z = R[:, 2]
    pitch = float(np.arcsin(np.clip(-z[2], -1.0, 1.0)))
    yaw = float(np.arctan2(z[1], z[0]))
    M = tool_orientation(yaw, pitch).T @ R  # the turn about the optical axis left over
    roll = float(np.arctan2(M[1, 0], M[0, 0]))
    return ToolPose(tcp=np.asarray(c, dtype=float) + R @ TCP, yaw=yaw, pitch=pitch, roll=roll)


def scene_state(world: World) -> dict:
    """The scene as it stands, for reading why a correction failed: each object's centre, how far
    it leans from upright (degrees; a box or cylinder on its side reads about 90) and how high its
    underside sits above the table top (about 0 resting there, on whichever face); the tool's
    centre point, whether the gripper is closed and whether both fingers touch the object moved
    (push's object, stack's small one)."""
    from sim.scene import TABLE_TOP

    objects = []
    for i, spec in enumerate(world.spec.objects):
        p, R = world.object_position(i), world.object_rotation(i)
        objects.append(
            {
                "shape": spec.shape,
                "xyz": [round(float(v), 4) for v in p],
                "tilt_deg": round(float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))), 1),
                "above_table_m": round(float(p[2] - TABLE_TOP - world.object_half_height(i)), 4),
            }
        )
    tcp = world.tcp()
    moved = MOVED_OBJECT["push" if len(objects) == 1 else "stack"]
    return {
        "objects": objects,
        "tcp": [round(float(v), 4) for v in tcp],
        "gripper_closed": bool(world.gripper_closed),
        "in_fingers": world.object_in_fingers(moved),
    }


NEAR_M = 0.02  # the tool's centre point this near the object's side across the table (and down at it)


def tool_at_object(world: World, task: str) -> bool:
    """Whether the tool is at the object the task moves (push's object, stack's small one), where a
    push starts or a grasp closes: its centre point within ``NEAR_M`` of the object's side across
    the table, and no more than ``core.evaluation.DOWN_M`` above its top."""
    gap, down = tool_beside(world, MOVED_OBJECT[task])
    return gap <= NEAR_M and down


PRESSING_M = 0.06  # a tool centre point this low above the table, held up by the workspace, presses it
HELD_UP_M = 0.005  # and the safety layer took this much or more off the step it was asked for


def presses_table(step: dict) -> bool:
    """Whether a closed loop's step (``robot.control``'s record: observed ``pose``, the asked
    ``action``, the ``sent`` one and the safety layer's ``clipped``) drove the tool into the table:
    the workspace clipped the command by ``HELD_UP_M`` or more and the tool's centre point was under
    ``PRESSING_M`` above the table. (A demonstration replayed is lifted a millimetre or two at its
    grasp, where its fingertips brush the workspace's floor: that is not pressing.) Stack's policies
    end there short of the object, the floor holding them up while each step asks to go on down."""
    from sim.scene import TABLE_TOP

    if "workspace" not in (step.get("clipped") or []) or "sent" not in step:
        return False
    held_up = np.linalg.norm(np.asarray(step["action"][:3], dtype=float) - np.asarray(step["sent"][:3], dtype=float))
    R, c = np.asarray(step["pose"]["R"], dtype=float), np.asarray(step["pose"]["c"], dtype=float)
    return bool(held_up >= HELD_UP_M and (c + R @ TCP)[2] - TABLE_TOP < PRESSING_M)


TIPPED_DEG = 30.0  # leaning this far from upright, an object has been knocked over
OFF_TABLE_M = -0.05  # its centre this far below where it would stand: it fell off the table


def why_correction_failed(task: str, at_takeover: dict, at_end: dict, timed_out: bool = False) -> str:
    """A failed correction's likely cause, from :func:`scene_state` at its start and end: an object
    knocked over or off the table, before the takeover (by the policy) or during it; else the
    recording's time ran out (``sim.record.MAX_SECONDS``), or "upright, not finished" (a missed
    grasp or push that ran out of tries).

    >>> up = {"objects": [{"tilt_deg": 0.0, "above_table_m": 0.0}] * 2}
    >>> down = {"objects": [{"tilt_deg": 0.0, "above_table_m": 0.0}, {"tilt_deg": 88.0, "above_table_m": -0.01}]}
    >>> why_correction_failed("stack", down, down), why_correction_failed("stack", up, down)
    ('the object knocked over before the takeover', 'the object knocked over during the correction')
    """
    moved = MOVED_OBJECT[task]
    names = {moved: "the object", 0: "the large object"} if task == "stack" else {0: "the object"}
    for state, when in ((at_takeover, "before the takeover"), (at_end, "during the correction")):
        for i in sorted(names, key=lambda i: i != moved):
            o = state["objects"][i]
            if o["above_table_m"] < OFF_TABLE_M:
                return f"{names[i]} off the table {when}"
            if o["tilt_deg"] > TIPPED_DEG:
                return f"{names[i]} knocked over {when}"
    return "out of time" if timed_out else "upright, not finished"


def takeover_state(task: str, state: dict) -> str:
    """What the demonstrator found when it took over (from :func:`scene_state`): stack — the small
    object "held" (in both fingers, 2 cm or more off the table), "on the large object" (resting up
    there), "knocked over", or "upright on the table"; push — "knocked over" or "upright on the
    table".

    >>> takeover_state("push", {"objects": [{"tilt_deg": 3.0, "above_table_m": 0.0}], "gripper_closed": False})
    'upright on the table'
    """
    o = state["objects"][MOVED_OBJECT[task]]
    if task == "stack" and o["above_table_m"] >= 0.02 and state.get("in_fingers", state["gripper_closed"]):
        return "held"
    if task == "stack" and o["above_table_m"] >= 0.01:
        return "on the large object"
    return "knocked over" if o["tilt_deg"] > TIPPED_DEG else "upright on the table"


def record_takeover(
    world: World, cfg: EpisodeConfig, out: Path | str, *, after_steps: int, by: str = ""
) -> EpisodeResult:
    """Film the demonstrator of ``cfg.seed`` finishing the task from the world's present state.

    ``world`` must be the scene of ``cfg`` (task, seed, split, look) at ``cfg``'s frame rate and
    size; it stays open; stack's grasps are approached as ``cfg.approach`` says, push's stroke is
    ``cfg.stroke``. ``after_steps``, ``by`` (who had been driving) and the scene as the demonstrator
    found it (:func:`scene_state`, ``at_start``) go into the meta's ``takeover``.
    """
    if len(world.spec.objects) != (1 if cfg.task == "push" else 2):
        raise ValueError(f"the world is not a {cfg.task} scene")
    size = (world.intrinsics.width, world.intrinsics.height)
    if size != (cfg.width, cfg.height) or world.fps != cfg.fps:
        raise ValueError(
            f"the world films {size[0]}×{size[1]} at {world.fps:g} fps, the config asks for "
            f"{cfg.width}×{cfg.height} at {cfg.fps}"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rs = random_streams(cfg.seed)
    start_pose(rs["hand"])  # the demonstration's start drawn and put aside: the same person's pace and tremor
    hand = Hand(rs["hand"], cfg.fps, tool_pose_of(*world.tool_pose()))
    hand.gripper_closed = bool(world.gripper_closed)
    # the grasp approached and the push stroked the way the demonstrations it joins were
    script = SCRIPTS[cfg.task](world, hand, rs["script"], Plan(approach=cfg.approach, stroke=cfg.stroke))
    takeover = {"after_steps": int(after_steps), "by": by, "at_start": scene_state(world)}
    return capture(world, script, cfg, out, extra={"takeover": takeover})
