"""Where a stack policy closed its gripper, against where the small object stood (issue 15).

Reads a study arm's closed-loop episodes (``arms/stack/<arm>/episodes/<seed>/steps.jsonl``: the
tool's pose and the gripper command sent at each step) and, for every close (the command going
from open to closed), prints how high the tool's centre point was above the small object's top
and how far across the table from its side, with the object where the scene put it
(``sim.tasks.task_scene`` from the seed: an object the tool knocked before the close is read where
it stood). Then a summary: closes at the object (within ``NEAR_M`` across, no higher than
``DOWN_M`` above its top), beside it at its height, and high above; the misses at its height split
along the camera's heading; the episodes that end with the tool climbed away, over
``CLIMBED_M`` above the table; and the steps the tool spent pressing the table (held up by the
safety layer's workspace, its centre point under ``sim.takeover.PRESSING_M`` above the table) and how far from
the object it pressed. Last, the grasps split by which side of the camera's heading the small
object stood at the start (``start_bearing``).

    .venv/bin/python bench/closes.py bench-results/study/arms/stack/spatial-grip3-100-home/episodes

``--plot PATH`` draws each arm's closes, gap across against height above the object's top.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from core.action import GRIPPER  # noqa: E402
from core.evaluation import DOWN_M  # noqa: E402
from robot.recording import STEPS, SUMMARY, read_steps  # noqa: E402
from sim.env import random_streams  # noqa: E402
from sim.scene import TABLE_TOP  # noqa: E402
from sim.takeover import NEAR_M, presses_table  # noqa: E402
from sim.tasks import task_scene  # noqa: E402
from sim.tool import TCP  # noqa: E402


def small_object(episode: Path, split: str, seed: int | None):
    """The scene's small object (of scene ``seed``, else the episode folder's name) where it stood."""
    spec = task_scene(random_streams(int(episode.name) if seed is None else seed)["scene"], "stack", split)
    return spec.objects[1]


def tool_at(step: dict) -> tuple[np.ndarray, np.ndarray]:
    """A recorded step's camera rotation and the tool centre point in the world."""
    R, c = np.array(step["pose"]["R"]), np.array(step["pose"]["c"])
    return R, c + R @ TCP


def closes(episode: Path, split: str = "heldout", seed: int | None = None) -> list[dict]:
    """Each close in one episode (of scene ``seed``, else the folder's name): its step, the tool's
    height above the small object's top and its gap to the object's side across the table (metres)."""
    top = small_object(episode, split, seed)
    xy, top_z = np.array(top.xy), TABLE_TOP + 2 * top.half_height
    out, was_closed = [], False
    for step in read_steps(episode):
        closed = step["sent"][GRIPPER] > 0.5
        if closed and not was_closed:
            R, tcp = tool_at(step)
            gap = float(np.linalg.norm(tcp[:2] - xy)) - top.footprint_radius
            ahead, aside = heading_split(R, xy - tcp[:2])
            out.append(
                {
                    "step": step["step"],
                    "above_top_m": float(tcp[2] - top_z),
                    "gap_m": gap,
                    "ahead_m": ahead,
                    "aside_m": aside,
                }
            )
        was_closed = closed
    return out


def pressing(episode: Path, split: str = "heldout", seed: int | None = None) -> list[float]:
    """The steps of one episode at which the safety layer held the tool up off the table
    (``sim.takeover.presses_table``): the tool's gap to the small object's side across the table at
    each (metres), in step order."""
    top = small_object(episode, split, seed)
    return [
        float(np.linalg.norm(tool_at(step)[1][:2] - np.array(top.xy))) - top.footprint_radius
        for step in read_steps(episode)
        if presses_table(step)
    ]


def start_bearing(episode: Path, split: str = "heldout", seed: int | None = None) -> float:
    """Where the small object stood from the tool at the episode's first step: its bearing off the
    camera's heading across the table (degrees; positive: to the camera's right)."""
    R, tcp = tool_at(read_steps(episode)[0])
    ahead, right = heading_split(R, np.array(small_object(episode, split, seed).xy) - tcp[:2])
    return float(np.degrees(np.arctan2(right, ahead)))


def grasped(episode: Path) -> bool:
    """Whether the episode's small object rose off the table (its summary's milestone)."""
    return bool(json.loads((episode / SUMMARY).read_text())["milestones"].get("grasped"))


def heading_split(R: np.ndarray, miss_xy: np.ndarray) -> tuple[float, float]:
    """The tool-to-object offset across the table (``miss_xy``, m) split along the camera's heading
    (its optical axis, OpenCV z, laid flat on the table): how far the object is *ahead* of the tool
    centre point (negative: behind it, the tool went too far) and how far to the camera's right
    (negative: left). Depth along the view is what one wrist camera sees worst."""
    forward = np.array(R)[:2, 2]
    forward = forward / max(float(np.linalg.norm(forward)), 1e-9)
    right = np.array([-forward[1], forward[0]])  # z laid flat, turned a quarter towards image x
    if float(np.dot(right, np.array(R)[:2, 0])) < 0:
        right = -right
    return float(np.dot(miss_xy, forward)), float(np.dot(miss_xy, right))


LONG_PRESS = 30  # an episode pressing the table this many control steps (3 s at 10 Hz) is stuck there
CLIMBED_M = 0.35  # an episode that ends with the tool's centre this high above the table climbed away


def end_height(episode: Path) -> tuple[float, bool]:
    """The tool centre point's height above the table at the episode's last step (m), and whether
    the gripper was ever closed in it."""
    steps = read_steps(episode)
    return float(tool_at(steps[-1])[1][2] - TABLE_TOP), any(s["sent"][GRIPPER] > 0.5 for s in steps)


WHERE = ("at the object", "beside it, at its height", "high above it")


def where(close: dict) -> str:
    """One of ``WHERE``: within ``NEAR_M`` of its side and no higher than ``DOWN_M`` above its top;
    farther across at that height; or higher."""
    if close["above_top_m"] > DOWN_M:
        return WHERE[2]
    return WHERE[0] if close["gap_m"] <= NEAR_M else WHERE[1]


def median_signed_and_size(values: list[float]) -> str:
    """``+1.2 (3.4) cm``: the median of the signed values and of their sizes; ``—`` for none."""
    if not values:
        return "—"
    return f"{np.median(values) * 100:+.1f} ({np.median(np.abs(values)) * 100:.1f}) cm"


def plot(found: dict[str, list[dict]], path: Path) -> None:
    """Every close of each arm: its gap to the object's side across the table against its height
    above the object's top (cm), the region "at the object" shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.add_patch(plt.Rectangle((-5, -5), 5 + NEAR_M * 100, 5 + DOWN_M * 100, color="tab:green", alpha=0.15))
    for (name, every), marker in zip(found.items(), "os^vD", strict=False):
        gap = [c["gap_m"] * 100 for c in every]
        height = [c["above_top_m"] * 100 for c in every]
        ax.scatter(gap, height, s=14, marker=marker, alpha=0.7, label=f"{name} ({len(every)})")
    ax.set_xlabel("gap to the small object's side across the table (cm)")
    ax.set_ylabel("height above its top (cm)")
    ax.set_title("where the gripper closed (shaded: at the object)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", type=Path, nargs="+", help="arms/stack/<arm>/episodes folders")
    ap.add_argument("--split", default="heldout", help="the scenes' split (the closed loop's: heldout)")
    ap.add_argument("--plot", type=Path, help="a PNG of every close, gap against height")
    args = ap.parse_args()
    drawn = {}
    print(
        f"| episodes | closing episodes | closes | {' | '.join(WHERE)} | gap at its height (median) "
        "| object ahead / to the right, at its height (median, median of absolute) "
        f"| ended > {CLIMBED_M * 100:.0f} cm up (never closed) "
        f"| steps pressing the table: median per episode / episodes with {LONG_PRESS}+ / gap there (median) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    sides = {}
    for folder in args.episodes:
        eps = sorted(p for p in folder.iterdir() if (p / STEPS).exists())
        found = {p.name: closes(p, args.split) for p in eps}
        every = [c for cs in found.values() for c in cs]
        drawn[folder.parent.name] = every
        kinds = [where(c) for c in every]
        at_height = [c for c in every if c["above_top_m"] <= DOWN_M]
        low = [c["gap_m"] for c in at_height]
        median = f"{np.median(low) * 100:.1f} cm" if low else "—"
        high = [e for e in map(end_height, eps) if e[0] > CLIMBED_M]
        split = " / ".join(median_signed_and_size([c[k] for c in at_height]) for k in ("ahead_m", "aside_m"))
        pressed = [pressing(p, args.split) for p in eps]
        gaps = [g for gs in pressed for g in gs]
        press = f"{np.median([len(g) for g in pressed]):.0f} / {sum(len(g) >= LONG_PRESS for g in pressed)} / " + (
            f"{np.median(gaps) * 100:.1f} cm" if gaps else "—"
        )
        print(
            f"| {folder.parent.name} ({len(eps)}) | {sum(bool(cs) for cs in found.values())} | {len(every)} | "
            + " | ".join(str(kinds.count(w)) for w in WHERE)
            + f" | {median} | {split} | {len(high)} ({sum(not ever for _, ever in high)}) | {press} |"
        )
        judged = [p for p in eps if (p / SUMMARY).exists()]
        sides[f"{folder.parent.name} ({len(judged)})"] = [
            (start_bearing(p, args.split) > 0, grasped(p)) for p in judged
        ]
    print("\n| episodes | grasped: the object starting left of the heading | right of it |")
    print("| --- | --- | --- |")
    for name, found in sides.items():
        counts = [f"{sum(g for r, g in found if r == right)}/{sum(r == right for r, _ in found)}" for right in (0, 1)]
        print(f"| {name} | {counts[0]} | {counts[1]} |")
    if args.plot:
        plot(drawn, args.plot)
        print(f"picture: {args.plot}")


if __name__ == "__main__":
    main()
