"""Finger labels from simulated episodes' ground truth (``demoat fingers labels-from-sim``)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from core.coco import FingerLabel, write
from core.frames import SMALL, to_small
from core.video import frames


def frame_name(episode: Path, k: int) -> str:
    """The labelled frame's file name: the episode's folder name and the frame's place in its video."""
    return f"{episode.name}_{k:05d}.jpg"


def frame_names(episodes: list[Path], every: int = 3) -> list[str]:
    """The names :func:`from_sim_episodes` gives the frames it would write, read from the episodes'
    metadata (one record per frame in the video) without decoding a frame."""
    names = []
    for ep in episodes:
        count = len(json.loads((ep / "meta.json").read_text())["frames"])
        names += [frame_name(ep, k) for k in range(0, count, every)]
    return names


def from_sim_episodes(episodes: list[Path], out_dir: Path, every: int = 3, only: set[str] | None = None) -> Path:
    """Labelled small frames from simulated episodes (their ground truth), as COCO in ``out_dir``:
    every ``every``-th frame, or only those named in ``only`` (:func:`frame_names`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    labels = []
    for ep in episodes:
        meta = json.loads((ep / "meta.json").read_text())
        full = (meta["width"], meta["height"])
        by_index = {f["index"]: f for f in meta["frames"]}
        for k, (i, _stamp, img) in enumerate(frames(ep / "video.mp4")):
            if k % every or (only is not None and frame_name(ep, k) not in only):
                continue
            rec = meta["frames"][k] if k < len(meta["frames"]) else by_index.get(i)
            name = frame_name(ep, k)
            small = cv2.resize(np.ascontiguousarray(img[..., ::-1]), (SMALL, SMALL), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(out_dir / name), small, [cv2.IMWRITE_JPEG_QUALITY, 92])
            tips = [(*to_small(t["u"], t["v"], full), t["visibility"]) for t in rec["fingertips"]]
            labels.append(FingerLabel(name, SMALL, SMALL, tips, rec["gripper"], labeller="simulator"))
    path = out_dir / "labels.json"
    write(path, labels)
    return path
