"""Policy throughput: training samples/s per model with augmentations on and off, and inference per
image at batch 1.

    .venv/bin/python bench/policy.py --threads 2 --steps 20

Builds a synthetic snapshot of full-size 240×240 frames (policy.synthetic), then for each model
times ``policy.train.train_step`` (batch 16, 224 crops, Adam) with every augmentation on
(crop, jitter, rotate, cutout, flip) and with none: two runs whose steps alternate one by one, so
that load from other processes falls on both alike; the median step time of each. Inference is
``LoadedPolicy.predict`` on a 640×480 RGB frame (preprocessing included) and the model alone.
The kNN baseline has no gradient steps: its row gives bank fitting in frames/s. Prints Markdown
tables; docs/benchmarks.md and docs/policy.md record the figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from policy.augment import NAMES, Augment  # noqa: E402
from policy.dataset import SnapshotSteps  # noqa: E402
from policy.loss import LossWeights  # noqa: E402
from policy.models import build_model  # noqa: E402
from policy.preprocess import from_config  # noqa: E402
from policy.runtime import load_policy  # noqa: E402
from policy.snapshot import load_snapshot, write_snapshot  # noqa: E402
from policy.synthetic import synthetic_episodes  # noqa: E402
from policy.train import TrainConfig, train, train_step  # noqa: E402

# bench name → (model, its parameters, its preprocessing): the spatial net as the study's arms use it
MODELS = {
    "paper": ("paper", {}, {}),
    "resnet18": ("resnet18", {}, {}),
    "knn": ("knn", {}, {}),
    "spatial": ("spatial", {"width": 32}, {"size": 72, "crop": 64}),
    "spatial-h3": ("spatial", {"width": 32}, {"size": 72, "crop": 64, "history": 3}),
}


class Trainer:
    """One model's training steps with a fixed augmentation set (for alternating timings)."""

    def __init__(self, name: str, steps: SnapshotSteps, augmentations, batch: int, seed: int) -> None:
        torch.manual_seed(seed)
        model, params, _ = MODELS[name]
        self.pre = steps.preprocess
        self.model = build_model(model, {"input_size": self.pre.crop, "history": self.pre.history, **params})
        self.opt = torch.optim.Adam(self.model.parameters(), lr=1e-4)
        self.gen = torch.Generator().manual_seed(seed)
        self.aug, self.w = Augment(augmentations, crop=self.pre.crop), LossWeights()
        self.steps, self.batch = steps, batch
        self.step()  # warm-up

    def step(self) -> float:
        t = time.perf_counter()
        train_step(
            self.model, self.opt, self.steps, self.aug, self.pre, self.w, self.batch, self.gen, torch.device("cpu")
        )
        return time.perf_counter() - t


def time_on_off(model_name: str, steps: SnapshotSteps, n: int, batch: int) -> tuple[float, float]:
    """Median seconds per step with every augmentation and with none, the two runs' steps
    alternating one by one, so that other processes' load falls on both alike."""
    on, off = Trainer(model_name, steps, NAMES, batch, 0), Trainer(model_name, steps, (), batch, 0)
    t_on, t_off = [], []
    for _ in range(n):
        t_on.append(on.step())
        t_off.append(off.step())
    return statistics.median(t_on), statistics.median(t_off)


def time_augment(steps: SnapshotSteps, batch: int, n: int = 20) -> float:
    frames, actions = steps.batch(range(batch))
    aug, gen = Augment(NAMES, crop=steps.preprocess.crop), torch.Generator().manual_seed(0)
    aug(frames, actions, gen)
    t = time.perf_counter()
    for _ in range(n):
        aug(frames, actions, gen)
    return (time.perf_counter() - t) / n


def time_inference(policy, frame: np.ndarray, n: int = 100) -> tuple[float, float, float]:
    """ms per predict with preprocessing (median), the model alone (median) and predict's fastest run."""
    x = policy.preprocess(frame).repeat(1, policy.history, 1, 1)  # with history: the frame as its own past
    full, bare = [], []
    with torch.inference_mode():
        for _ in range(5):
            policy.predict(frame)
        for _ in range(n):
            t = time.perf_counter()
            policy.predict(frame)
            full.append(time.perf_counter() - t)
            t = time.perf_counter()
            policy.model(x)
            bare.append(time.perf_counter() - t)
    return 1000 * statistics.median(full), 1000 * statistics.median(bare), 1000 * min(full)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20, help="timed training steps with and without augmentation")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--models", default="paper,resnet18,knn,spatial,spatial-h3", help=f"from {', '.join(MODELS)}")
    ap.add_argument("--inference-only", action="store_true", help="skip the training throughput")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    work = Path(tempfile.mkdtemp(prefix="policy-bench-"))
    write_snapshot(work / "snap", synthetic_episodes(4, steps=32, splits=("train",)), {"task": "push"})
    snap = load_snapshot(work / "snap")

    decoded: dict = {}

    def steps_for(name: str) -> SnapshotSteps:
        """The training steps under this model's preprocessing, decoded once per preprocessing."""
        pre = from_config(MODELS[name][2])
        if pre not in decoded:
            decoded[pre] = SnapshotSteps(snap.select("train"), pre)
            decoded[pre].batch(range(len(decoded[pre])))  # decode every frame once: the bench times training, not JPEG
        return decoded[pre]

    steps = steps_for("paper")
    frame = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores (nproc), torch {torch.__version__}, "
        f"{args.threads} threads, batch {args.batch}\n"
    )
    print(f"augmentation alone (all five, batch {args.batch}): {1000 * time_augment(steps, args.batch):.1f} ms\n")
    print(
        "| model | train samples/s, aug on | aug off | on/off | predict ms (batch 1, with preprocessing) "
        "| fastest predict ms | model ms |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.models.split(","):
        model, params, preprocess = MODELS[name]
        cfg = TrainConfig(
            model=model, model_params=params, preprocess=preprocess, steps=1, batch_size=2, augmentations=[]
        )
        out = train(cfg, snap, work / name)
        policy = load_policy(out)
        predict_ms, model_ms, fastest_ms = time_inference(policy, frame)
        if name == "knn":
            t = time.perf_counter()
            train(cfg, snap, work / "knn-again")
            rate = len(steps) / (time.perf_counter() - t)
            print(
                f"| knn (bank of {policy.model.bank_size}) | fit {rate:.0f} frames/s | – | – | {predict_ms:.2f} "
                f"| {fastest_ms:.2f} | {model_ms:.2f} |"
            )
            continue
        if args.inference_only:
            print(f"| {name} | – | – | – | {predict_ms:.2f} | {fastest_ms:.2f} | {model_ms:.2f} |")
            continue
        t_on, t_off = time_on_off(name, steps_for(name), args.steps, args.batch)
        s_on, s_off = args.batch / t_on, args.batch / t_off
        print(
            f"| {name} | {s_on:.1f} | {s_off:.1f} | {100 * s_on / s_off:.0f} % | {predict_ms:.2f} | {fastest_ms:.2f} "
            f"| {model_ms:.2f} |"
        )


if __name__ == "__main__":
    main()
