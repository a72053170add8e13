"""Simulation and rendering throughput, and the time to record a batch of episodes.

    .venv/bin/python bench/sim_throughput.py --episodes 100 --out /tmp/sim-bench

Prints a Markdown table; docs/benchmarks.md records the figures with the machine they ran on.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

import sim  # noqa: E402,F401
from sim.record import EpisodeConfig, random_streams, record_episode  # noqa: E402
from sim.tasks import task_scene  # noqa: E402
from sim.tool import camera_centre_for_tcp, tool_orientation  # noqa: E402
from sim.world import World  # noqa: E402


def throughput(width: int, height: int, frames: int = 150) -> dict[str, float]:
    spec = task_scene(random_streams(7)["scene"], "push", "train")
    w = World(spec, width=width, height=height)
    R = tool_orientation(np.pi / 2, np.radians(45))
    c = camera_centre_for_tcp(R, np.array([0.0, -0.1, 0.85]))
    w.set_tool_pose(R, c)
    t = time.perf_counter()
    for k in range(frames):
        w.advance(R, c + np.array([0.0005 * k, 0, 0]), k % 60 < 30)
    physics = frames / (time.perf_counter() - t)
    w.render()
    t = time.perf_counter()
    for _ in range(frames):
        w.render()
    render = frames / (time.perf_counter() - t)
    w.close()
    return {"physics": physics, "render": render}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", type=Path, default=Path("/tmp/demoat-sim-bench"))
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()

    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    print("\n| resolution | physics only (frames/s) | render only (frames/s) |\n| --- | --- | --- |")
    for w, h in ((320, 240), (640, 480)):
        r = throughput(w, h)
        print(f"| {w}×{h} | {r['physics']:.0f} | {r['render']:.0f} |")

    per = args.episodes // 4
    cells = [(task, split) for task in ("push", "stack") for split in ("train", "heldout")]
    stats = defaultdict(list)
    t0 = time.perf_counter()
    n = 0
    for task, split in cells:
        for i in range(per):
            seed = 10_000 + 1000 * cells.index((task, split)) + i
            t = time.perf_counter()
            r = record_episode(
                EpisodeConfig(task=task, seed=seed, split=split, width=args.width, height=args.height),
                args.out / f"{task}_{split}_{seed}",
            )
            stats[(task, split)].append((r.success, r.frames, time.perf_counter() - t))
            n += 1
            print(
                f"  {n}/{per * 4} {task} {split} seed {seed}: success={r.success} frames={r.frames}",
                file=sys.stderr,
                flush=True,
            )
    total = time.perf_counter() - t0
    print("\n| task | split | episodes | success | mean frames | seconds/episode | recorded frames/s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for (task, split), rows in stats.items():
        ok = sum(r[0] for r in rows)
        frames = sum(r[1] for r in rows)
        secs = sum(r[2] for r in rows)
        print(
            f"| {task} | {split} | {len(rows)} | {ok}/{len(rows)} ({100 * ok / len(rows):.0f} %) | "
            f"{frames / len(rows):.0f} | {secs / len(rows):.1f} | {frames / secs:.0f} |"
        )
    print(
        f"\n{n} episodes at {args.width}×{args.height} recorded in {total / 60:.1f} min ({total / n:.1f} s per episode)"
    )


if __name__ == "__main__":
    main()
