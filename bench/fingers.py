"""Fingertip detector and gripper state: accuracy, transitions, speed and a learning curve.

    .venv/bin/python bench/fingers.py --out /tmp/fingers-bench --steps 500

Records simulated episodes (ground-truth fingertips and gripper), labels 240×240 frames from
them as an annotator would (COCO), trains detectors from 20/40/80/155 labelled frames, and prints
Markdown tables: PCK@5px and gripper accuracy on held-out labelled frames of held-out episodes
(other rooms and objects), per-frame gripper accuracy and transition timing on whole held-out
videos, and inference frames per second at 240×240 on the CPU (2 threads). The learning curve is
saved as a PNG (``--plot``). docs/fingers.md and docs/benchmarks.md record the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from core import coco  # noqa: E402
from sim.record import EpisodeConfig, record_episode  # noqa: E402
from workers.fingers.sim_labels import from_sim_episodes  # noqa: E402


def spread(labels: list, n: int, seed: int = 0) -> list:
    """``n`` labels spread evenly over the pool (every episode, both states), as the labelling
    queue picks them."""
    if n >= len(labels):
        return list(labels)
    idx = np.linspace(0, len(labels) - 1, n).round().astype(int)
    return [labels[i] for i in idx]


def transitions(states: np.ndarray) -> list[tuple[int, int]]:
    """(frame, new state) where the state changes."""
    return [(i, int(states[i])) for i in range(1, len(states)) if states[i] != states[i - 1]]


def transition_errors(truth: np.ndarray, pred: np.ndarray) -> tuple[list[int], int]:
    """Per true transition, frames to the nearest predicted one in the same direction; and the
    number of predicted transitions left unmatched (spurious flips)."""
    t, p = transitions(truth), transitions(pred)
    used, errs = set(), []
    for i, s in t:
        cands = [(abs(j - i), k) for k, (j, ps) in enumerate(p) if ps == s and k not in used]
        if not cands:
            errs.append(10**6)
            continue
        d, k = min(cands)
        used.add(k)
        errs.append(d)
    return errs, len(p) - len(used)


def fps_240(ckpt: dict, seconds: float = 6.0) -> dict:
    import torch

    from workers.fingers.detector import predict_array

    torch.set_num_threads(2)
    imgs = np.random.default_rng(0).integers(0, 255, (64, 240, 240, 3), dtype=np.uint8)
    out = {}
    for batch in (64, 1):  # batches of 64 as the pipeline runs it; one frame at a time
        predict_array(ckpt, imgs[:8], batch=batch)  # warm up
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 2:
            predict_array(ckpt, imgs, batch=batch)
            n += len(imgs)
        out[batch] = n / (time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/demoat-fingers-bench"))
    ap.add_argument("--steps", type=int, default=500, help="training steps per detector")
    ap.add_argument("--sizes", default="20,40,80,155", help="labelled-set sizes for the learning curve")
    ap.add_argument("--train-episodes", type=int, default=6)
    ap.add_argument("--test-episodes", type=int, default=4)
    ap.add_argument("--plot", type=Path, default=Path("docs/fingers_learning_curve.png"))
    args = ap.parse_args()

    import torch

    from workers.fingers.predict import predict_source
    from workers.fingers.train import evaluate, train

    torch.set_num_threads(2)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"torch {torch.__version__}, {args.steps} training steps, batch 16"
    )
    t0 = time.perf_counter()
    eps = {"train": [], "heldout": []}
    for split, n, base in (("train", args.train_episodes, 500), ("heldout", args.test_episodes, 900)):
        for k in range(n):
            task = ("push", "stack")[k % 2]
            d = args.out / "episodes" / f"{split}_{task}_{k}"
            if not (d / "meta.json").exists():
                record_episode(EpisodeConfig(task=task, seed=base + k, split=split), d)
            eps[split].append(d)
    pool_path = args.out / "pool" / "labels.json"
    if not pool_path.exists():
        from_sim_episodes(eps["train"], args.out / "pool", every=9)
    test_path = args.out / "test" / "labels.json"
    if not test_path.exists():
        from_sim_episodes(eps["heldout"], args.out / "test", every=6)
    pool, test = coco.read(pool_path), coco.read(test_path)
    print(
        f"episodes recorded and labelled in {time.perf_counter() - t0:.0f} s: pool {len(pool)} frames "
        f"from {len(eps['train'])} training episodes, test {len(test)} frames from "
        f"{len(eps['heldout'])} held-out episodes (other rooms and objects), 640×480 video, 240×240 frames"
    )

    sizes = [int(s) for s in args.sizes.split(",")]
    curve, ckpts = [], {}
    for n in sizes:
        labels = spread(pool, n)
        t = time.perf_counter()
        ckpt = train(labels, args.out / "pool", steps=args.steps, batch=16, seed=0)
        secs = time.perf_counter() - t
        m = evaluate(ckpt, test, args.out / "test")
        curve.append({"labels": len(labels), "seconds": secs, **m})
        ckpts[n] = ckpt
        print(
            f"  trained on {len(labels)} frames in {secs:.0f} s: PCK@5 {m['pck5']:.3f}, "
            f"gripper {m['gripper_accuracy']:.3f}",
            flush=True,
        )

    print("\n### Held-out labelled frames (learning curve)\n")
    print("| labelled frames | training (s) | PCK@5px | mean tip error (px) | gripper accuracy |")
    print("| --- | --- | --- | --- | --- |")
    for r in curve:
        print(
            f"| {r['labels']} | {r['seconds']:.0f} | {100 * r['pck5']:.1f} % | {r['mean_error_px']:.2f} | "
            f"{100 * r['gripper_accuracy']:.1f} % |"
        )

    best = ckpts[sizes[-1]]
    print(f"\n### Whole held-out videos, every frame at 30 fps (detector from {sizes[-1]} labels)\n")
    print("| episode | frames | gripper accuracy | transitions (true / predicted) | timing error (frames) |")
    print("| --- | --- | --- | --- | --- |")
    all_correct, all_frames, all_errs, spurious_total = 0, 0, [], 0
    for ep in eps["heldout"]:
        meta = json.loads((ep / "meta.json").read_text())
        truth = np.array([f["gripper"] for f in meta["frames"]])
        rows = predict_source(best, ep / "video.mp4")
        pred = np.array([r["state"] for r in rows])[: len(truth)]
        errs, spurious = transition_errors(truth, pred)
        all_correct += int((truth == pred).sum())
        all_frames += len(truth)
        all_errs += errs
        spurious_total += spurious
        shown = ", ".join(str(e) if e < 10**6 else "missed" for e in errs) or "–"
        print(
            f"| {ep.name} | {len(truth)} | {100 * np.mean(truth == pred):.1f} % | "
            f"{len(transitions(truth))} / {len(transitions(pred))} | {shown} |"
        )
    worst = max(all_errs) if all_errs else 0
    print(
        f"| all | {all_frames} | {100 * all_correct / all_frames:.1f} % | {len(all_errs)} true, "
        f"{spurious_total} spurious | max {worst if worst < 10**6 else 'missed'} |"
    )

    speed = fps_240(best)
    print("\n### Inference at 240×240 on the CPU (torch.set_num_threads(2))\n")
    print("| batch | frames/s |\n| --- | --- |")
    for b, f in speed.items():
        print(f"| {b} | {f:.0f} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    xs = [r["labels"] for r in curve]
    ax.plot(xs, [100 * r["pck5"] for r in curve], "o-", label="PCK@5px")
    ax.plot(xs, [100 * r["gripper_accuracy"] for r in curve], "s-", label="gripper-state accuracy")
    ax.axhline(95, color="grey", ls=":", lw=1)
    ax.axhline(98, color="grey", ls="--", lw=1)
    ax.set_xlabel("labelled frames")
    ax.set_ylabel("% on held-out frames")
    ax.set_xticks(xs)
    ax.set_title(f"Fingertip detector learning curve ({args.steps} steps)")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    args.plot.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.plot)
    (args.out / "curve.json").write_text(json.dumps(curve, indent=1))
    print(f"\nlearning curve plot: {args.plot}; total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
