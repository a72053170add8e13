"""Closed-loop evaluation episodes (the robot controller's records) as a snapshot, and from there in
the LeRobot v3.0 layout with ``next.success``: what the robot saw (``video.mp4``, one frame per
control step) and what it was sent (``steps.jsonl``'s ``sent``: metres and a rotation, after
safety), so evaluation data joins the same tools as the demonstrations.

Example::

    path = export_evaluations([("e0", folder0, True), ("e1", folder1, False)], "push", out / "lerobot", 10.0)
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from core.action import ACTION_DIM
from core.frames import SMALL
from core.video import frames as decode
from policy.snapshot import EpisodeData, write_snapshot
from workers.datasets.lerobot import export_lerobot


def evaluation_episode(episode_id: str, folder: Path, success: bool | None) -> EpisodeData | None:
    """One recorded episode; None when it has no step to learn from."""
    steps = [json.loads(line) for line in (folder / "steps.jsonl").read_text().splitlines() if line.strip()]
    if not steps or not (folder / "video.mp4").exists():
        return None
    imgs = [
        cv2.resize(np.ascontiguousarray(img), (SMALL, SMALL), interpolation=cv2.INTER_AREA)
        for _i, _t, img in decode(folder / "video.mp4")
    ]
    n = min(len(steps), len(imgs))
    if n == 0:
        return None
    actions = np.zeros((n, ACTION_DIM), np.float32)
    actions[:, 3] = actions[:, 7] = 1.0  # no motion unless one was sent (a dropped or refused step)
    for t, s in enumerate(steps[:n]):
        if s.get("sent") is not None:
            actions[t] = s["sent"]
    summary = json.loads((folder / "summary.json").read_text()) if (folder / "summary.json").exists() else {}
    return EpisodeData(
        id=episode_id,
        frames=np.stack(imgs[:n]),
        actions=actions,
        split="train",
        scale=1.0,
        metric_scale_m=1.0,
        labels={
            "source": "closed-loop evaluation",
            "success": success,
            "outcome": summary.get("outcome"),
            "seed": summary.get("spec", {}).get("seed"),
        },
    )


def export_evaluations(episodes: list[tuple[str, Path, bool | None]], task: str, out: Path, fps: float) -> Path | None:
    """The episodes ``(id, record folder, success)`` in the LeRobot layout at ``out``; None if none
    of them has a step."""
    eps = [e for e in (evaluation_episode(i, f, s) for i, f, s in episodes) if e is not None]
    if not eps:
        return None
    tmp = Path(tempfile.mkdtemp(prefix="evaluation-snapshot-"))
    try:
        write_snapshot(
            tmp / "snapshot", eps, {"task": task, "label_source": "ground_truth", "source": "closed-loop evaluation"}
        )
        success = {e.id: bool(e.labels["success"]) for e in eps if e.labels["success"] is not None}
        return export_lerobot(tmp / "snapshot", out, fps=fps, success=success)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
