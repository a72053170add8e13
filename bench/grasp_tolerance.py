"""How far from the small object can the grabber close and still lift it? (issue 15, stack)

The stack demonstrator's grasp (``sim.demonstrators.StackScript``: over the object, straight down
to its grasp height, close, lift) is played with the tool's centre point put off the object's
centre by a fixed offset, along the camera's heading (forward, away from the demonstrator) or
across it (sideways), one grasp per scene and offset, and each counted held when the object is in
both fingers with its underside 2 cm or more off the table after the lift (the demonstrator's own
test). It measures the simulated grabber, not a policy: the misses a policy may make and still
grasp. ``bench/closes.py`` says how far off the policies close.

    .venv/bin/python bench/grasp_tolerance.py --scenes 16 --split heldout

Prints, per object kind and axis, the scenes held at each offset (cm).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from sim.demonstrators import MIN_TCP_HEIGHT, Plan, StackScript, start_pose  # noqa: E402
from sim.env import random_streams  # noqa: E402
from sim.hand import Hand, ToolPose  # noqa: E402
from sim.scene import TABLE_TOP  # noqa: E402
from sim.tasks import task_scene  # noqa: E402
from sim.world import World  # noqa: E402

AXES = ("heading", "across")
FIRST_SEED = 910_000  # scenes no demonstration or closed-loop list uses (core.evaluation.seed_list)


def offset_grasp(seed: int, split: str, axis: str, offset_m: float, look: str = "home") -> tuple[str, bool]:
    """One grasp of scene ``seed``'s small object with the tool ``offset_m`` off its centre along
    ``axis``: the object's kind, and whether the lift held it."""
    rs = random_streams(seed)
    world = World(task_scene(rs["scene"], "stack", split, look=look), width=64, height=48, fps=30, samples=1)
    try:
        world.settle(5)
        hand = Hand(rs["hand"], 30, start_pose(rs["hand"]))
        script = StackScript(world, hand, rs["script"], Plan())
        first = hand.current()
        world.set_tool_pose(first.R_wc, first.c)

        def play(frames) -> None:
            for f in frames:
                world.advance(f.R_wc, f.c, f.gripper_closed)

        o = world.object_position(1)
        yaw = script._grasp_yaw(1, script.top)
        heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        along = heading if axis == "heading" else np.array([-heading[1], heading[0], 0.0])
        grasp = np.array([o[0], o[1], TABLE_TOP + max(world.object_half_height(1), MIN_TCP_HEIGHT)]) + along * offset_m
        above = ToolPose(grasp + np.array([0.0, 0.0, 0.1]), yaw, script.pitch, hand.pose.roll)
        play(script.move(above))
        play(script.move(above.moved(tcp=grasp, roll=0.0), speed=0.1))
        play(script.grip(True))
        play(script.move(hand.pose.moved(tcp=grasp + np.array([0.0, 0.0, 0.15])), speed=0.15))
        return world.spec.objects[1].kind, script._held(TABLE_TOP)
    finally:
        world.close()


def tolerance(scenes: int, split: str, offsets_cm: list[float], look: str = "home") -> dict:
    """{(axis, kind, offset_cm): [held, …]} over ``scenes`` scenes from ``FIRST_SEED``."""
    out: dict = {}
    jobs = [(axis, seed, d) for axis in AXES for seed in range(FIRST_SEED, FIRST_SEED + scenes) for d in offsets_cm]
    for axis, seed, d in tqdm(jobs, desc="grasps", unit="grasp"):
        kind, held = offset_grasp(seed, split, axis, d / 100, look)
        out.setdefault((axis, kind, d), []).append(held)
    return out


def table(result: dict, offsets_cm: list[float]) -> str:
    rows = ["| axis | object | " + " | ".join(f"{d:+g} cm" for d in offsets_cm) + " |"]
    rows.append("| --- | --- | " + " | ".join("---" for _ in offsets_cm) + " |")
    for axis, kind in sorted({(a, k) for a, k, _ in result}):
        cells = []
        for d in offsets_cm:
            held = result.get((axis, kind, d), [])
            cells.append(f"{sum(held)}/{len(held)}")
        rows.append(f"| {axis} | {kind} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--split", default="heldout", choices=["train", "heldout"])
    ap.add_argument("--look", default="home")
    ap.add_argument("--offsets", default="-5,-4,-3,-2,-1,0,1,2,3,4,5", help="cm, comma-separated")
    args = ap.parse_args()
    offsets = [float(x) for x in args.offsets.split(",")]
    print(table(tolerance(args.scenes, args.split, offsets, args.look), offsets))


if __name__ == "__main__":
    main()
