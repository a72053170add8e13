"""How well the stack demonstrator takes over from states a policy leaves (issue 15, DAgger).

In each scene the tool is shoved twice through seeded random poses near the small object (within
4 cm across, from grasping height to 5 cm above it, yaw ±0.8 rad, pitch 50–70°, the gripper
closed or open at random), as a policy that hovers at the object, presses beside it or closes on
nothing does. Then the scene's demonstrator takes over (``sim.takeover.record_takeover``). Prints
what the demonstrator found (``takeover_state``) against corrections recorded and failed, and the
failed ones' causes (``why_correction_failed``). No trained policy needed: a few minutes on a CPU.

    MUJOCO_GL=egl .venv/bin/python bench/takeover_probe.py --scenes 40 --cache /tmp/demoat-takeover-probe

Resumable: each scene's row is appended to ``rows.jsonl`` in ``--cache``; a rerun goes on from
there (a new ``--tag`` starts afresh, e.g. after changing the demonstrator).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.evaluation import wilson_interval  # noqa: E402
from sim.demonstrators import MIN_TCP_HEIGHT  # noqa: E402
from sim.env import GrabberEnv  # noqa: E402
from sim.record import MAX_SECONDS, EpisodeConfig  # noqa: E402
from sim.scene import TABLE_TOP  # noqa: E402
from sim.takeover import record_takeover, scene_state, takeover_state, why_correction_failed  # noqa: E402
from sim.tool import camera_centre_for_tcp, tool_orientation  # noqa: E402

SIZE = (96, 72)  # the picture does not matter here; small renders fast
FIRST_SEED = 700_000  # away from the study's recording seeds


def shove(env: GrabberEnv, rng: np.random.Generator, times: int = 2) -> None:
    """The tool driven through ``times`` random poses near the small object, 1.5 s each."""
    w = env.world
    top = w.spec.objects[1]
    for _ in range(times):
        o = w.object_position(1)
        grasp_z = TABLE_TOP + max(top.half_height, MIN_TCP_HEIGHT)
        tcp = np.array(
            [o[0] + rng.uniform(-0.04, 0.04), o[1] + rng.uniform(-0.04, 0.04), grasp_z + rng.uniform(-0.005, 0.05)]
        )
        R = tool_orientation(np.pi / 2 + rng.uniform(-0.8, 0.8), np.radians(rng.uniform(50, 70)))
        env.move_to(R, camera_centre_for_tcp(R, tcp), int(rng.random() < 0.5), 1.5)
    env.hold(0.3)


def probe_scene(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    env = GrabberEnv("stack", width=SIZE[0], height=SIZE[1])
    try:
        env.reset(seed=seed, split="train")
        shove(env, rng)
        found = scene_state(env.world)
        cfg = EpisodeConfig(task="stack", seed=seed, split="train", width=SIZE[0], height=SIZE[1])
        with tempfile.TemporaryDirectory(prefix="takeover-probe-") as tmp:
            rec = record_takeover(env.world, cfg, tmp, after_steps=0, by="takeover_probe")
        end = scene_state(env.world)
    finally:
        env.close()
    timed_out = rec.frames >= int(MAX_SECONDS * cfg.fps)
    return {
        "seed": seed,
        "found": takeover_state("stack", found),
        "success": bool(rec.success),
        "cause": None if rec.success else why_correction_failed("stack", found, end, timed_out),
        "seconds": round(rec.seconds_of_video, 2),
    }


def report(rows: list[dict]) -> None:
    n, ok = len(rows), sum(r["success"] for r in rows)
    lo, hi = wilson_interval(ok, n)
    print(f"\n{ok}/{n} corrections succeeded = {100 * ok / max(n, 1):.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]\n")
    print("| what the demonstrator found | recorded | failed |\n| --- | --- | --- |")
    found: dict[str, list[int]] = {}
    for r in rows:
        found.setdefault(r["found"], [0, 0])[0 if r["success"] else 1] += 1
    for state, (k, f) in sorted(found.items(), key=lambda kv: -sum(kv[1])):
        print(f"| {state} | {k} | {f} |")
    causes: dict[str, int] = {}
    for r in rows:
        if not r["success"]:
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1
    if causes:
        print("\n| why a correction failed | scenes |\n| --- | --- |")
        for cause, k in sorted(causes.items(), key=lambda kv: -kv[1]):
            print(f"| {cause} | {k} |")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--cache", type=Path, default=Path("bench-results/takeover-probe"))
    ap.add_argument("--tag", default="current", help="a folder of its own under --cache")
    args = ap.parse_args(argv)
    folder = args.cache / args.tag
    folder.mkdir(parents=True, exist_ok=True)
    rows_path = folder / "rows.jsonl"
    rows = [json.loads(line) for line in rows_path.read_text().splitlines()] if rows_path.exists() else []
    done = {r["seed"] for r in rows}
    with open(rows_path, "a") as out:
        for seed in tqdm(range(FIRST_SEED, FIRST_SEED + args.scenes), desc="takeover probe", unit="scene"):
            if seed in done:
                continue
            row = probe_scene(seed)
            out.write(json.dumps(row) + "\n")
            out.flush()
            rows.append(row)
    report([r for r in rows if r["seed"] < FIRST_SEED + args.scenes])


if __name__ == "__main__":
    main()
