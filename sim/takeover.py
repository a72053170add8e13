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

from sim.demonstrators import SCRIPTS, Plan, start_pose
from sim.hand import Hand, ToolPose
from sim.record import EpisodeConfig, EpisodeResult, capture, random_streams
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


def record_takeover(
    world: World, cfg: EpisodeConfig, out: Path | str, *, after_steps: int, by: str = ""
) -> EpisodeResult:
    """Film the demonstrator of ``cfg.seed`` finishing the task from the world's present state.

    ``world`` must be the scene of ``cfg`` (task, seed, split, look) at ``cfg``'s frame rate and
    size; it stays open. ``after_steps`` and ``by`` (who had been driving) go into the meta's
    ``takeover``.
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
    script = SCRIPTS[cfg.task](world, hand, rs["script"], Plan())
    return capture(world, script, cfg, out, extra={"takeover": {"after_steps": int(after_steps), "by": by}})
