"""Snapshot episodes from what the pipeline and the simulator leave: plain functions over folders.

- :func:`from_workspace`: a demo's pipeline outputs (``frames.json``, ``frames/small/*.jpg``,
  ``actions.csv``) → one episode per trajectory segment (a gap is never bridged), the action at
  frame t being the pipeline's normalised motion to t+1 and the gripper at t+1.
- :func:`from_sim_episode`: a recorded simulated episode (``video.mp4``, ``groundtruth.txt``,
  ``meta.json``) → its frames sampled like the pipeline's and the simulator's ground-truth actions,
  at metric scale; with a pipeline workspace of the same video, the pipeline's labels with the
  ground truth beside them (``actions_gt``), so a study can compare the two.

Example::

    eps = from_workspace(ws, episode_id="d12", scene="kitchen", objects=["mug"])
    write_snapshot(folder, assign_splits(eps, test_scenes=["garage"]), {"task": "push"})
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np

from core.action import ACTION_DIM, actions_from_poses
from core.frames import SMALL
from core.trajectory import read_tum
from core.video import frames as decode
from policy.snapshot import EpisodeData

MISSING_GRIPPER = ("refuse", "open", "closed")
MIN_STEPS = 3  # shorter segments teach nothing and are left out


class EpisodeError(ValueError):
    """A demo or recording that cannot become a snapshot episode; the message says why."""


def from_workspace(
    ws: Path,
    *,
    episode_id: str,
    scene: str = "",
    objects: list[str] | None = None,
    demo_id: int | None = None,
    missing_gripper: str = "refuse",
    labels: dict | None = None,
    metric_scale: float | None = None,
) -> list[EpisodeData]:
    """The demo's trajectory segments as episodes (split "train"; :func:`assign_splits` decides).

    ``missing_gripper`` says what to do when the fingers stage left no gripper labels: refuse
    (the default), or take the gripper as always open or always closed. ``metric_scale`` is metres
    per trajectory unit when known (a calibrated device, or the simulator's alignment).
    """
    if missing_gripper not in MISSING_GRIPPER:
        raise EpisodeError(f"missing_gripper must be one of {', '.join(MISSING_GRIPPER)}, not {missing_gripper!r}")
    ws = Path(ws)
    for name in ("frames.json", "actions.csv"):
        if not (ws / name).exists():
            raise EpisodeError(f"{episode_id}: the pipeline left no {name} (did every stage finish?)")
    frames = json.loads((ws / "frames.json").read_text())["frames"]
    by_stamp = {round(f["stamp"], 6): k for k, f in enumerate(frames)}
    with open(ws / "actions.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    segments: dict[int, list[dict]] = {}
    for r in rows:
        segments.setdefault(int(r["segment"]), []).append(r)
    out = []
    for seg, steps in sorted(segments.items()):
        if len(steps) < MIN_STEPS:
            continue
        idx = [by_stamp[round(float(r["stamp"]), 6)] for r in steps]
        actions = np.zeros((len(steps), ACTION_DIM), np.float32)
        for t, r in enumerate(steps):
            actions[t, :9] = [float(r[k]) for k in ("dx", "dy", "dz", "r11", "r21", "r31", "r12", "r22", "r32")]
            actions[t, 9] = _gripper(r["gripper"], missing_gripper, episode_id)
        scale = float(steps[0]["scale"])
        out.append(
            EpisodeData(
                id=f"{episode_id}_s{seg}" if len(segments) > 1 else episode_id,
                frames=[ws / "frames" / "small" / frames[k]["name"] for k in idx],
                actions=actions,
                split="train",
                scene=scene,
                objects=list(objects or []),
                demo_id=demo_id,
                scale=scale,
                metric_scale_m=scale * metric_scale if metric_scale else None,
                labels={
                    **(labels or {}),
                    "segment": seg,
                    "gripper": "fingers stage" if steps[0]["gripper"] != "" else f"assumed {missing_gripper}",
                },
            )
        )
    if not out:
        raise EpisodeError(f"{episode_id}: no trajectory segment of {MIN_STEPS} steps or more")
    return out


def _gripper(value: str, missing: str, episode_id: str) -> float:
    if value != "":
        return float(value)
    if missing == "refuse":
        raise EpisodeError(
            f"{episode_id} has no gripper labels (no finger detector was accepted when it was "
            "processed): accept a detector and re-run its fingers stage, or build with "
            "missing_gripper 'open' or 'closed'"
        )
    return 1.0 if missing == "closed" else 0.0


def sample_every(source_fps: float, frames_fps: float) -> int:
    """Every how many video frames the pipeline samples one (its frames stage's rule)."""
    return max(1, int(round((source_fps or 30) / frames_fps)))


def from_sim_episode(folder: Path, *, frames_fps: float = 10.0, workspace: Path | None = None) -> EpisodeData:
    """A recorded simulated episode with the simulator's ground-truth actions.

    Frames are sampled as the pipeline samples them (every ``source fps / frames_fps`` frames) and
    squashed to the small size; actions are the true camera motion between sampled frames, divided
    by the largest step (metric scale known: the simulator works in metres), with the true gripper
    at t+1. With ``workspace`` (the pipeline run on the same video), the actions are the pipeline's
    and the ground truth rides along as ``actions_gt`` (steps where the pipeline has no action — an
    unregistered frame — are left out of both). Steps during which the demonstrator slipped off course
    (``slip`` in the recording's frames) are the episode's ``unimitated`` steps.
    """
    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    gt = read_tum(folder / "groundtruth.txt")
    every = sample_every(meta["fps"], frames_fps)
    imgs, index = [], []
    for i, _stamp, img in decode(folder / "video.mp4", every):
        imgs.append(cv2.resize(np.ascontiguousarray(img), (SMALL, SMALL), interpolation=cv2.INTER_AREA))
        index.append(i)
    if len(index) < MIN_STEPS + 1:
        raise EpisodeError(f"{folder.name}: only {len(index)} frames; too short for an episode")
    acts = actions_from_poses(gt.R[index], gt.c[index])
    grip = np.array([meta["frames"][i]["gripper"] for i in index], np.float32)
    # step k moves from sampled frame index[k] to index[k + 1]: a slip if the hand slipped on the way
    slipped = {
        k for k in range(len(index) - 1) if any(f.get("slip") for f in meta["frames"][index[k] + 1 : index[k + 1] + 1])
    }
    truth = np.concatenate([acts.dx, acts.rot6d, grip[1:, None]], axis=1).astype(np.float32)
    objects = [o["kind"] for o in meta.get("objects", []) if o.get("role") in ("object", "top", "base")]
    # a demonstrator's correction from where a policy had taken the tool (sim.takeover), beside the
    # same seed's demonstration and the other rounds' corrections there (each named by the policy
    # that drove: DAgger's rounds take over in the same scenes)
    name = folder.name
    if meta.get("takeover"):
        name += "-takeover" + (f"-{meta['takeover']['by']}" if meta["takeover"].get("by") else "")
    common = {
        "scene": f"room{meta['room']}",
        "objects": objects,
        "split": "train",
        "labels": {
            "source": "simulator",
            "seed": meta["seed"],
            "sim_split": meta["split"],
            "success": meta["success"],
            "aberrant": meta["aberrant"],
            **({"takeover": meta["takeover"]} if meta.get("takeover") else {}),
        },
    }
    if workspace is None:
        return EpisodeData(
            id=name,
            frames=np.stack(imgs[:-1]),
            actions=truth,
            scale=acts.scale,
            metric_scale_m=acts.scale,
            unimitated=sorted(slipped),
            **common,
        )
    (pipe,) = from_workspace(workspace, episode_id=name, missing_gripper="open")[:1]
    names = [Path(p).name for p in pipe.frames]
    sampled = {f"{i:06d}.jpg": k for k, i in enumerate(index)}
    keep = [sampled[n] for n in names if n in sampled and sampled[n] < len(truth)]
    actions = pipe.actions[: len(keep)].copy()
    if pipe.labels["gripper"] != "fingers stage":  # no detector ran: the gripper is the simulator's
        actions[:, 9] = truth[keep][:, 9]
    return EpisodeData(
        id=name,
        frames=[Path(p) for p in pipe.frames][: len(keep)],
        actions=actions,
        actions_gt=truth[keep],
        unimitated=[j for j, k in enumerate(keep) if k in slipped],
        scale=pipe.scale,
        metric_scale_m=None,
        **{**common, "labels": {**common["labels"], "source": "pipeline"}},
    )
